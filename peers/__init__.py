"""Peer marker detectors: one wrapper per third-party library, in this project's conventions.

Below both the conformance harness (its peer implementations and the ecosystem adapters)
and the detector metrics of :mod:`simulation`: this package depends only on
:mod:`reference` and on the wrapped libraries.

- :mod:`agvloc.peers.wrapper` -- :class:`~agvloc.peers.wrapper.PeerDetector` (a callable
  ``image -> list[Detection]`` with a name and the dictionary it reads), the grey
  conversion every library needs, and the reference detector in the same wrapper;
- :mod:`agvloc.peers.opencv_aruco` -- ``cv2.aruco.ArucoDetector`` and ``cv2.solvePnP`` on a
  square marker;
- :mod:`agvloc.peers.apriltag` -- AprilTag 3 through ``pupil_apriltags``, its corner order,
  pixel offset and tag frame converted.

Every detection is a :class:`agvloc.reference.markers.detector.Detection`: corners TL, TR, BR,
BL of the marker frame, pixel-centre coordinates (the centre of the top-left pixel is
(0, 0)); every pose is ``R_marker_cam, t_marker_cam`` of the marker frame (x right, y up,
z out of the marker) in the camera's optical frame.
"""
