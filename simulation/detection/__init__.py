"""Evaluating detectors: the chapter-4 metrics on the golden sets (:mod:`.metrics`)."""
