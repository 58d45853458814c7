"""Reference implementations of the thesis's equation families.

Giacomazzo, *Indoor and outdoor localization for AGVs in the primary aluminum
industry*, Padova 2020. One module per family:

- :mod:`agvloc.reference.camera` -- pinhole camera, intrinsics, distortion (ch. 3)
- :mod:`agvloc.reference.frames` -- rotations, quaternions, rigid transforms, the
  marker-to-vehicle frame chain (4.1.3, Listing B.1)
- :mod:`agvloc.reference.markers` -- ALVAR marker codec, image equations, detector and
  pose (4.1)
- :mod:`agvloc.reference.rssi` -- Friis / log-distance RSSI model (5.1)
- :mod:`agvloc.reference.trilateration` -- linearized least squares and
  maximum-likelihood trilateration, Cramer-Rao bound (5.2)
- :mod:`agvloc.reference.ekf` -- the 15-state extended Kalman filter (ch. 6)
- :mod:`agvloc.reference.wifi_ekf` -- RSSI links fused directly in the EKF (eq 5.4 as h(x);
  not in the thesis), its 16-state common-mode extension and bounds
- :mod:`agvloc.reference.imu` -- the IMU measurement model (7.3.2)

Errors raised on bad input are in :mod:`agvloc.reference.errors`.
"""

__version__ = "0.1.0"
