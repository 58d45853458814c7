"""Adapters of third-party libraries to the suite's operations, and their registry.

Each module wraps one library (its docstring says which calls answer which
operation, what conventions it converts, what it delegates to the reference and
why, and what its ``defaults`` and ``tuned`` variants set). They are ordinary
implementations under test::

    python -m conformance --impl conformance.adapters.scipy_adapter:ScipyFrames

and ``python -m conformance --matrix`` runs every one listed in :data:`REGISTRY`
into one matrix (``docs/ecosystem/``).
"""

from __future__ import annotations

__all__ = ["REGISTRY"]

#: key (the matrix's column) -> ``module:Class``, in the matrix's column order.
REGISTRY: dict[str, str] = {
    "reference": "conformance.reference_impl:ReferenceImplementation",
    "opencv-camera": "conformance.adapters.opencv:OpenCVCameraDefaults",
    "opencv-camera-tuned": "conformance.adapters.opencv:OpenCVCameraTuned",
    "opencv-aruco": "conformance.adapters.opencv:OpenCVArucoDefaults",
    "opencv-aruco-tuned": "conformance.adapters.opencv:OpenCVArucoTuned",
    "opencv-aruco-ippe-square": "conformance.adapters.opencv:OpenCVArucoIppeSquare",
    "pupil-apriltags": "conformance.adapters.apriltag_adapter:PupilAprilTag",
    "scipy-frames": "conformance.adapters.scipy_adapter:ScipyFrames",
    "transforms3d": "conformance.adapters.transforms3d_adapter:Transforms3dFrames",
    "pytransform3d": "conformance.adapters.pytransform3d_adapter:Pytransform3dFrames",
    "pyquaternion": "conformance.adapters.pyquaternion_adapter:PyquaternionFrames",
    "scipy-trilateration": "conformance.adapters.scipy_adapter:ScipyTrilaterationDefaults",
    "scipy-trilateration-tuned": "conformance.adapters.scipy_adapter:ScipyTrilaterationTuned",
    "filterpy-ekf": "conformance.adapters.filterpy_adapter:FilterpyEKFDefaults",
    "filterpy-ekf-tuned": "conformance.adapters.filterpy_adapter:FilterpyEKFTuned",
}
