"""agvloc: reference implementation and conformance suite for camera-marker and Wi-Fi
localization of automated guided vehicles (Giacomazzo, Padova 2020).

Everything the package installs lives under this one name:

- :mod:`agvloc.reference` -- the thesis's equation families, one module each (the bottom layer:
  it imports nothing else of ours);
- :mod:`agvloc.fixtures` -- the thesis's data, golden images and test vectors, checksummed;
- :mod:`agvloc.peers` -- one wrapper per third-party marker library (OpenCV ArUco, AprilTag),
  in the project's conventions;
- :mod:`agvloc.simulation` -- rendering, detector evaluation and the chapter-8 experiment;
- :mod:`agvloc.conformance` -- the suite, its harness and pytest plugin
  (``python -m agvloc.conformance``).

In the repository these are the top-level folders ``reference/``, ``fixtures/``, ``peers/``,
``simulation/`` and ``conformance/``; ``agvloc/`` holds symbolic links to them, so that the import
system, the wheel, mypy and pytest all see one tree named ``agvloc`` (a setuptools package-dir
mapping would exist only in the editable install's import hook, which mypy and pytest's module
naming do not follow).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("agvloc")
except PackageNotFoundError:  # run from a checkout that was never installed
    __version__ = "0.0.0+unknown"
