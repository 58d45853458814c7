"""Fiducial markers (thesis section 4.1): ALVAR codec, image equations, detector, pose.

- :mod:`reference.markers.codec` -- the ALVAR resolution-5 marker the thesis's
  detector read (ids 0..255), encoder, ALVAR-faithful and strict decoders.
- :mod:`reference.markers.detector` -- :class:`Detection` and
  :func:`detect_markers`, the Table 4.2 pipeline on OpenCV primitives.
"""

from reference.markers.codec import (
    DecodeResult,
    alvar_cells,
    decode_cells,
    marker_image,
    mirror_id,
)

__all__ = [
    "DecodeResult",
    "alvar_cells",
    "decode_cells",
    "marker_image",
    "mirror_id",
]
