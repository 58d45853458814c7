"""Fiducial markers (thesis section 4.1): ALVAR codec, image equations, detector, pose.

- :mod:`agvloc.reference.markers.codec` -- the ALVAR resolution-5 marker the thesis's
  ``ar_track_alvar`` read (ids 0..255): cells, images, an ALVAR-faithful and a
  strict decoder, mirror pairs.
- :mod:`agvloc.reference.markers.dictionaries` -- ALVAR and OpenCV's predefined
  dictionaries (``aruco_original``, ``apriltag_36h11``, ...) for the detector;
  printable PNGs with their physical size.
- :mod:`agvloc.reference.markers.coding` -- 4.1.2's parity, Hamming and CRC-16 steps.
- :mod:`agvloc.reference.markers.imaging` -- 4.1.1's spatial operation (eq 4.1), Sobel
  (4.2) and Gaussian (4.3) kernels.
- :mod:`agvloc.reference.markers.detector` -- :class:`Detection`,
  :func:`detect_markers`: the Table 4.2 pipeline on OpenCV primitives.
- :mod:`agvloc.reference.markers.pose` -- IPPE-square marker pose and the vehicle pose
  through :mod:`agvloc.reference.frames` with the chapter-8 gates.
- :mod:`agvloc.reference.markers.synthetic` -- frames with exactly known corners.
"""

from agvloc.reference.markers.codec import (
    DecodeResult,
    alvar_cells,
    decode_cells,
    marker_image,
    mirror_id,
)
from agvloc.reference.markers.detector import (
    Detection,
    DetectorParams,
    detect_markers,
    detect_markers_in_files,
)
from agvloc.reference.markers.dictionaries import get_dictionary, write_marker_png
from agvloc.reference.markers.pose import MarkerPose, estimate_marker_pose

__all__ = [
    "DecodeResult",
    "Detection",
    "DetectorParams",
    "MarkerPose",
    "alvar_cells",
    "decode_cells",
    "detect_markers",
    "detect_markers_in_files",
    "estimate_marker_pose",
    "get_dictionary",
    "marker_image",
    "mirror_id",
    "write_marker_png",
]
