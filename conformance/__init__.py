"""Conformance suite for camera-marker and Wi-Fi localization implementations."""

__version__ = "0.1.0"
