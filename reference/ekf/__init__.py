"""The 15-state extended Kalman filter of thesis chapter 6, as robot_localization runs it.

The thesis (Giacomazzo 2020, ch. 6) fuses marker poses (indoor), Wi-Fi positions (outdoor)
and IMU rates and accelerations in an EKF; the node it actually ran is ROS
``robot_localization``'s ``ekf_localization_node``, whose maths this package follows
(``src/ekf.cpp``, ``src/filter_base.cpp``). Read in this order:

- :mod:`~agvloc.reference.ekf.state`: the state of eq 6.10, its conventions (REP-103, SI units,
  angle order and wrapping) and robot_localization's constants;
- :mod:`~agvloc.reference.ekf.model`: the motion model of eq 6.11 and its exact Jacobian;
- :mod:`~agvloc.reference.ekf.filter`: the filter equations 6.5-6.9 (predict, update in Joseph
  form, gating), the normative reference;
- :mod:`~agvloc.reference.ekf.single`: the same equations for one filter, in the order fastest
  for a single 15-vector (what ``predict`` and ``update`` hand a single filter to, and what
  :class:`Filter` calls), tested against :mod:`~agvloc.reference.ekf.filter`;
- :mod:`~agvloc.reference.ekf.stream`: the filter over time (:class:`Filter`,
  :class:`Measurement`, :class:`EstimateRecord`);
- :mod:`~agvloc.reference.ekf.batch`: N filters stepped together (:class:`BatchFilter`) by one of
  its engines (numpy, numba, C++), tested against :mod:`~agvloc.reference.ekf.filter`.

Helpers: :mod:`~agvloc.reference.ekf.checks` (argument checks), :mod:`~agvloc.reference.ekf.linalg`
(``S^-1``, ``F P F^T``). Angles are wrapped by :func:`agvloc.reference.frames.wrap_angle` and
rotations built by :func:`agvloc.reference.frames.rpy_to_matrix`; ``wrap_angle`` is re-exported
here under the name this package had.
"""

from agvloc.reference.ekf.batch import BATCH_CHUNK, BatchFilter, BatchUpdate
from agvloc.reference.ekf.filter import (
    UpdateResult,
    initialize_from_measurement,
    predict,
    two_d_pseudo_measurement,
    update,
)
from agvloc.reference.ekf.model import euler_rate_matrix, transition, transition_jacobian
from agvloc.reference.ekf.state import (
    ANGLE_INDICES,
    ANGULAR_VELOCITY,
    DEFAULT_INITIAL_COVARIANCE,
    LINEAR_ACCELERATION,
    LINEAR_VELOCITY,
    MEASUREMENT_INDICES,
    MINIMUM_MEASUREMENT_VARIANCE,
    ORIENTATION,
    PITCH_SINGULARITY_TOLERANCE,
    POSITION,
    ROBOT_LOCALIZATION_PROCESS_NOISE,
    STATE_NAMES,
    STATE_SIZE,
    TWO_D_INDICES,
    TWO_D_VARIANCE,
    QConvention,
)
from agvloc.reference.ekf.stream import EstimateRecord, Filter, Measurement
from agvloc.reference.frames import wrap_angle

__all__ = [
    "ANGLE_INDICES",
    "ANGULAR_VELOCITY",
    "BATCH_CHUNK",
    "DEFAULT_INITIAL_COVARIANCE",
    "LINEAR_ACCELERATION",
    "LINEAR_VELOCITY",
    "MEASUREMENT_INDICES",
    "MINIMUM_MEASUREMENT_VARIANCE",
    "ORIENTATION",
    "PITCH_SINGULARITY_TOLERANCE",
    "POSITION",
    "ROBOT_LOCALIZATION_PROCESS_NOISE",
    "STATE_NAMES",
    "STATE_SIZE",
    "TWO_D_INDICES",
    "TWO_D_VARIANCE",
    "BatchFilter",
    "BatchUpdate",
    "EstimateRecord",
    "Filter",
    "Measurement",
    "QConvention",
    "UpdateResult",
    "euler_rate_matrix",
    "initialize_from_measurement",
    "predict",
    "transition",
    "transition_jacobian",
    "two_d_pseudo_measurement",
    "update",
    "wrap_angle",
]
