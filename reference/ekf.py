"""The 15-state extended Kalman filter of thesis chapter 6, as robot_localization runs it.

The thesis (Giacomazzo 2020, ch. 6) fuses marker poses (indoor), Wi-Fi positions (outdoor)
and IMU rates and accelerations in an EKF; the node it actually ran is ROS
``robot_localization``'s ``ekf_localization_node``, whose maths this module follows
(``src/ekf.cpp``, ``src/filter_base.cpp``, summarised in the project's estimation notes).

State (eq 6.10), with the named slices of this module::

    index  0  1  2 | 3    4     5   | 6  7  8  | 9      10      11    | 12 13 14
           x  y  z | roll pitch yaw | vx vy vz | vroll  vpitch  vyaw  | ax ay az
           POSITION| ORIENTATION    | LINEAR_VELOCITY | ANGULAR_VELOCITY | LINEAR_ACCELERATION

Position and orientation are in the world frame (REP-103: x forward/east, y left/north,
z up; SI units: m, rad); velocities, angular rates and accelerations are in the body frame
(m/s, rad/s, m/s^2). Orientation is roll, pitch, yaw with ``R = Rz(yaw) Ry(pitch) Rx(roll)``
(scipy ``Rotation.from_euler("xyz", [roll, pitch, yaw])``), every angle wrapped to
(-pi, pi].

Departures from the printed thesis (errata, chapter 6):

- Eq 6.1: ``f`` is an n x 1 vector function, not n x n.
- Eq 6.11 is printed as a derivative; it is the discrete map ``x_k = f(x_{k-1}, dt)``
  (``omega_dot = omega_dot`` means ``omega_k = omega_{k-1}``), and ``R_{v,a}^w`` is not a
  rotation matrix: body rates map to Euler-angle rates through the Euler-rate matrix
  :func:`euler_rate_matrix`, singular at pitch = +-pi/2.
- Eq 6.6 adds ``Q`` once per step; robot_localization adds ``dt * Q`` (Q is a rate). Both
  exist in the field, so :func:`predict` takes the convention as a required argument.
- Eq 6.7: the innovation is ``z - h(x(k|k-1))`` with ``H`` evaluated at ``x(k|k-1)``, not
  at ``x(k-1|k-1)``; its angle entries are wrapped to (-pi, pi] (the text never says so).
- Eq 6.9: the gain ``L`` is n x m, not n x n, and both covariances are the a-priori
  ``P(k|k-1)``.

Every public function takes a single filter (``x`` of shape (15,), ``P`` of (15, 15)) or a
batch of independent filters along leading axes (``x`` of (..., 15), ``P`` of
(..., 15, 15)), the natural form of a Monte Carlo run. :class:`BatchFilter` steps N
filters at once in a faster order of the same computation, for Monte Carlo hot loops; the
functions stay the reference form it is tested against.
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack as _lapack

from reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    NonFiniteError,
    ShapeError,
)
from reference.validation import (
    MAX_SIZE,
    as_array,
    as_bool,
    as_choice,
    as_int,
    as_positive,
    finite_result,
)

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
    "body_to_world_rotation",
    "euler_rate_matrix",
    "initialize_from_measurement",
    "predict",
    "transition",
    "transition_jacobian",
    "two_d_pseudo_measurement",
    "update",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]

#: Length of the state vector of eq 6.10.
STATE_SIZE = 15
#: Position ``x, y, z`` in the world frame [m] (eq 6.10, items 1).
POSITION = slice(0, 3)
#: Orientation ``roll, pitch, yaw`` w.r.t. the world frame [rad] (eq 6.10, items 2).
ORIENTATION = slice(3, 6)
#: Linear velocity ``vx, vy, vz`` in the body frame [m/s] (eq 6.10, items 3).
LINEAR_VELOCITY = slice(6, 9)
#: Angular velocity ``vroll, vpitch, vyaw`` in the body frame [rad/s] (eq 6.10, items 4).
ANGULAR_VELOCITY = slice(9, 12)
#: Linear acceleration ``ax, ay, az`` in the body frame [m/s^2] (eq 6.10, items 5).
LINEAR_ACCELERATION = slice(12, 15)
#: Indices of the angle entries, wrapped to (-pi, pi] in the state and the innovation.
ANGLE_INDICES: tuple[int, ...] = (3, 4, 5)
#: Names of the state entries in order (robot_localization spells them the same way).
STATE_NAMES: tuple[str, ...] = (
    "x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz",
    "vroll", "vpitch", "vyaw", "ax", "ay", "az",
)  # fmt: skip

#: The entries each sensor of the thesis measures (ch. 6.4.2 and ch. 8): marker poses give
#: position and orientation, Wi-Fi trilateration position only, the IMU angular velocity
#: and (gravity removed) linear acceleration. ``h`` is a selection, so ``H`` is constant.
MEASUREMENT_INDICES: dict[str, tuple[int, ...]] = {
    "marker_pose": (0, 1, 2, 3, 4, 5),
    "wifi_position": (0, 1, 2),
    "imu": (9, 10, 11, 12, 13, 14),
}

#: robot_localization's default process noise (a rate: multiply by dt), the diagonal of
#: ``process_noise_covariance`` in its ``ekf_template.yaml``.
ROBOT_LOCALIZATION_PROCESS_NOISE: FloatArray = np.diag(
    [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
)
#: robot_localization's default initial estimate covariance, ``1e-9 I``.
DEFAULT_INITIAL_COVARIANCE: FloatArray = 1e-9 * np.eye(STATE_SIZE)
#: robot_localization raises measurement variances below this to it (``filter_base.cpp``).
MINIMUM_MEASUREMENT_VARIANCE = 1e-9
#: Entries robot_localization's ``two_d_mode`` fuses as zero: z, roll, pitch, vz, vroll,
#: vpitch, az (the thesis's chapter 8 evaluates only x, y and yaw).
TWO_D_INDICES: tuple[int, ...] = (2, 3, 4, 8, 9, 10, 14)
#: Variance of the ``two_d_mode`` pseudo-measurement, as robot_localization uses.
TWO_D_VARIANCE = 1e-6
#: |cos(pitch)| below which the Euler-rate matrix is treated as singular (gimbal lock).
PITCH_SINGULARITY_TOLERANCE = 1e-9

QConvention = Literal["per_step", "rate"]

# Relative tolerances for "symmetric positive semi-definite": loose enough for covariances
# printed to a few digits or propagated a million steps, tight enough to reject a
# non-symmetric matrix or a clearly negative eigenvalue.
_SYMMETRY_RTOL = 1e-9
_PSD_RTOL = 1e-9


# --------------------------------------------------------------------------- rotations


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles to the interval (-pi, pi] (robot_localization's ``angles::normalize``).

    ``pi`` stays ``pi`` and ``-pi`` maps to ``pi``. Works elementwise on any shape.
    Finite angles only (NaN and infinity have no direction); any finite angle wraps, though
    beyond about 1e16 rad float64 no longer resolves a turn.
    """
    a = as_array(angle, "angle")
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    # np.mod can round to exactly 2 pi for an argument just below a multiple of 2 pi.
    return np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)


def body_to_world_rotation(rpy: ArrayLike) -> FloatArray:
    """``R_v^w = Rz(yaw) Ry(pitch) Rx(roll)`` (REP-103), shape (..., 3, 3).

    Maps body-frame vectors to the world frame: ``p_w = R p_v``. This is the matrix
    ``R_{v,l}^w`` of eq 6.11 and ``R(alpha, beta, gamma)`` of eq 7.2. Equal to scipy's
    ``Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()``.
    """
    rpy = as_array(rpy, "rpy", (..., 3))
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    out = np.empty((*rpy.shape[:-1], 3, 3))
    out[..., 0, 0] = cy * cp
    out[..., 0, 1] = cy * sp * sr - sy * cr
    out[..., 0, 2] = cy * sp * cr + sy * sr
    out[..., 1, 0] = sy * cp
    out[..., 1, 1] = sy * sp * sr + cy * cr
    out[..., 1, 2] = sy * sp * cr - cy * sr
    out[..., 2, 0] = -sp
    out[..., 2, 1] = cp * sr
    out[..., 2, 2] = cp * cr
    return out


def _check_pitch(cos_pitch: FloatArray, name: str) -> None:
    if np.any(np.abs(cos_pitch) < PITCH_SINGULARITY_TOLERANCE):
        raise DegenerateGeometryError(
            name,
            "pitch is at +-pi/2 (|cos(pitch)| < "
            f"{PITCH_SINGULARITY_TOLERANCE:g}): the Euler-rate matrix is singular (gimbal lock)",
        )


def euler_rate_matrix(rpy: ArrayLike) -> FloatArray:
    """The Euler-rate matrix ``E`` with ``d(rpy)/dt = E(roll, pitch) omega_body``, (..., 3, 3).

    This is what eq 6.11 prints as the "rotation matrix" ``R_{v,a}^w``; it is not a
    rotation (errata)::

        E = [[1, sin(r) tan(p), cos(r) tan(p)],
             [0, cos(r),        -sin(r)      ],
             [0, sin(r)/cos(p), cos(r)/cos(p)]]

    Raises
    ------
    DegenerateGeometryError
        At pitch = +-pi/2 (``|cos(pitch)| < PITCH_SINGULARITY_TOLERANCE``).
    """
    rpy = as_array(rpy, "rpy", (..., 3))
    cr, sr = np.cos(rpy[..., 0]), np.sin(rpy[..., 0])
    cp, sp = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    _check_pitch(cp, "rpy")
    out = np.zeros((*rpy.shape[:-1], 3, 3))
    out[..., 0, 0] = 1.0
    out[..., 0, 1] = sr * sp / cp
    out[..., 0, 2] = cr * sp / cp
    out[..., 1, 1] = cr
    out[..., 1, 2] = -sr
    out[..., 2, 1] = sr / cp
    out[..., 2, 2] = cr / cp
    return out


# ------------------------------------------------------------------------- validation


def _as_state(x: ArrayLike, name: str = "x") -> FloatArray:
    return as_array(x, name, (..., STATE_SIZE))


def _check_psd(P: FloatArray, name: str) -> None:
    """Raise unless every matrix of ``P`` (..., n, n) is symmetric positive semi-definite.

    Symmetric within a relative ``1e-9`` of its largest entry; positive semi-definite when
    its smallest eigenvalue is >= ``-1e-9`` times its largest magnitude. A Cholesky
    factorization that succeeds proves definiteness cheaply; only when it fails are the
    eigenvalues computed, to accept semi-definite matrices (zero variances).
    """
    if P.size == 0:
        return
    if P.ndim == 2:  # one matrix: the same checks with less per-call overhead
        scale2 = float(np.abs(P).max())
        if float(np.abs(P - P.T).max()) > _SYMMETRY_RTOL * scale2:
            raise InvalidArgumentError(name, "not symmetric")
        if _lapack.dpotrf(P, lower=1, clean=0)[1] == 0:
            return  # Cholesky succeeded: positive definite
    scale = np.max(np.abs(P), axis=(-2, -1))
    asym = np.max(np.abs(P - np.swapaxes(P, -1, -2)), axis=(-2, -1))
    if np.any(asym > _SYMMETRY_RTOL * scale):
        raise InvalidArgumentError(name, "not symmetric")
    try:
        np.linalg.cholesky(P)
        return
    except np.linalg.LinAlgError:
        pass
    eig = np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, -1, -2)))
    if np.any(eig[..., 0] < -_PSD_RTOL * np.max(np.abs(eig), axis=-1)):
        raise InvalidArgumentError(
            name, f"not positive semi-definite (smallest eigenvalue {float(np.min(eig)):.3g})"
        )


def _as_covariance(
    P: ArrayLike, name: str, n: int, batch_shape: tuple[int, ...] | None = None
) -> FloatArray:
    arr = as_array(P, name, (..., n, n))
    if batch_shape and arr.ndim > 2:  # a single matrix broadcasts against any batch
        try:
            np.broadcast_shapes(arr.shape[:-2], batch_shape)
        except ValueError:
            raise ShapeError(
                name, f"batch shape {arr.shape[:-2]} does not match the state's {batch_shape}"
            ) from None
    _check_psd(arr, name)
    return arr


def _as_q_convention(q_convention: Any) -> str:
    return as_choice(q_convention, "q_convention", ("per_step", "rate"))


def _as_dt(dt: ArrayLike) -> float:
    return as_positive(dt, "dt", allow_zero=True)


def _as_indices(indices: Sequence[int] | ArrayLike) -> tuple[int, ...]:
    try:
        arr = np.asarray(indices)
    except (TypeError, ValueError):
        raise InvalidArgumentError("indices", "not a sequence of integers") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ShapeError("indices", f"expected a non-empty 1-D sequence, got shape {arr.shape}")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InvalidArgumentError("indices", f"not integers (dtype {arr.dtype})")
    out = tuple(int(i) for i in arr)
    bad = [i for i in out if not 0 <= i < STATE_SIZE]
    if bad:
        raise InvalidArgumentError(
            "indices", f"{bad} outside the state (valid: 0..{STATE_SIZE - 1})"
        )
    if len(set(out)) != len(out):
        raise InvalidArgumentError("indices", f"repeated entries in {list(out)}")
    return out


# ------------------------------------------------------------------- transition (6.11)


_TWO_PI = 2.0 * math.pi
_IDENTITY_FLAT_ARRAY: FloatArray = np.eye(STATE_SIZE).ravel()


def _flat_positions(entries: Sequence[tuple[int, int]]) -> NDArray[np.intp]:
    return np.array([r * STATE_SIZE + c for r, c in entries], dtype=np.intp)


# Flat indices into F of the entries _single_model computes, block by block.
_SINGLE_JACOBIAN_POSITIONS = _flat_positions(
    [(r, c) for r in range(3) for c in range(3, 6) if (r, c) != (2, 5)]
    + [(r, c) for r in range(3) for c in range(6, 9)]
    + [(r, c) for r in range(3) for c in range(12, 15)]
    + [(3, 3), (3, 4), (4, 3), (5, 3), (5, 4)]
    + [(3, 9), (3, 10), (3, 11), (4, 10), (4, 11), (5, 10), (5, 11)]
    + [(6, 12), (7, 13), (8, 14)]
)


def _wrap_scalar(a: float) -> float:
    w = math.pi - (math.pi - a) % _TWO_PI
    return w + _TWO_PI if w <= -math.pi else w


def _single_model(
    x: FloatArray, dt: float, *, jacobian: bool
) -> tuple[FloatArray, FloatArray | None]:
    """:func:`transition` and :func:`transition_jacobian` of one filter, in scalar arithmetic.

    The same equations as the batched code below, written with Python floats: for a single
    15-state filter numpy's per-call overhead, not arithmetic, dominates, and this path is
    several times faster. The tests check it against the batched path.
    """
    px, py, pz, r, p, y, vx, vy, vz, wr, wp, wy, ax, ay, az = x.tolist()
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    if abs(cp) < PITCH_SINGULARITY_TOLERANCE:
        _check_pitch(np.asarray(cp), "x")
    tp = sp / cp
    # R = Rz(yaw) Ry(pitch) Rx(roll), row by row.
    r00, r01, r02 = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r10, r11, r12 = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r20, r21, r22 = -sp, cp * sr, cp * cr
    h = 0.5 * dt * dt
    ux, uy, uz = vx * dt + h * ax, vy * dt + h * ay, vz * dt + h * az
    a = sr * wp + cr * wy
    b = cr * wp - sr * wy
    out = np.array(
        [
            px + r00 * ux + r01 * uy + r02 * uz,
            py + r10 * ux + r11 * uy + r12 * uz,
            pz + r20 * ux + r21 * uy + r22 * uz,
            _wrap_scalar(r + dt * (wr + tp * a)),
            _wrap_scalar(p + dt * b),
            _wrap_scalar(y + dt * a / cp),
            vx + dt * ax, vy + dt * ay, vz + dt * az,
            wr, wp, wy, ax, ay, az,
        ]
    )  # fmt: skip
    if not jacobian:
        return out, None
    rot = (r00, r01, r02, r10, r11, r12, r20, r21, r22)
    sec2 = 1.0 / (cp * cp)
    # The entries of the blocks, in the order of _SINGLE_JACOBIAN_POSITIONS.
    values = [
        # d position / d (roll, pitch, yaw) = d(R u)/d rpy, row by row
        (cy * sp * cr + sy * sr) * uy + (-cy * sp * sr + sy * cr) * uz,
        -cy * sp * ux + cy * cp * sr * uy + cy * cp * cr * uz,
        -sy * cp * ux + (-sy * sp * sr - cy * cr) * uy + (-sy * sp * cr + cy * sr) * uz,
        (sy * sp * cr - cy * sr) * uy + (-sy * sp * sr - cy * cr) * uz,
        -sy * sp * ux + sy * cp * sr * uy + sy * cp * cr * uz,
        cy * cp * ux + (cy * sp * sr - sy * cr) * uy + (cy * sp * cr + sy * sr) * uz,
        cp * cr * uy - cp * sr * uz,
        -cp * ux - sp * sr * uy - sp * cr * uz,
        *(dt * e for e in rot),  # d position / d v = R dt
        *(h * e for e in rot),  # d position / d a = R dt^2 / 2
        # d rpy / d (roll, pitch): I + dt d(E omega)/d(roll, pitch)
        1.0 + dt * b * tp, dt * a * sec2,
        -dt * a,
        dt * b / cp, dt * a * sp * sec2,
        # d rpy / d omega = E dt
        dt, dt * sr * tp, dt * cr * tp,
        dt * cr, -dt * sr,
        dt * sr / cp, dt * cr / cp,
        # d v / d a = I dt
        dt, dt, dt,
    ]  # fmt: skip
    F = _IDENTITY_FLAT_ARRAY.copy()
    F[_SINGLE_JACOBIAN_POSITIONS] = values
    return out, F.reshape(STATE_SIZE, STATE_SIZE)


def transition(x: ArrayLike, dt: float, *, validate: bool = True) -> FloatArray:
    """The discrete motion model ``x_k = f(x_{k-1}, dt)`` of eq 6.11 (robot_localization).

    With ``R = R_v^w(rpy)`` (:func:`body_to_world_rotation`) and ``E`` the Euler-rate matrix
    (:func:`euler_rate_matrix`), both taken at the start of the step::

        p     <- p + R (v dt + a dt^2 / 2)
        rpy   <- wrap(rpy + E(roll, pitch) omega dt)
        v     <- v + a dt
        omega <- omega,  a <- a

    Departure from the print: eq 6.11 writes this map as a derivative and ``R_{v,a}^w`` as a
    rotation matrix; it is a discrete map and ``E`` is the Euler-rate matrix (errata).

    Parameters
    ----------
    x:
        State(s), shape (15,) or (..., 15); see the module docstring for the layout.
    dt:
        Step [s], finite and >= 0 (``dt = 0`` returns ``x`` with angles wrapped).
    validate:
        Check the arguments (shape, finite, ``dt >= 0``). Turn off only in a hot loop whose
        inputs are already known to be valid.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        Bad ``x`` or ``dt`` (named in the error).
    DegenerateGeometryError
        Pitch at +-pi/2, where the Euler-rate matrix is singular.
    """
    validate = as_bool(validate, "validate")
    if validate:
        x = _as_state(x)
        dt = _as_dt(dt)
    else:
        x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        out = _single_model(x, dt, jacobian=False)[0]
        if validate:
            finite_result(out, "x", "the predicted state")
        return out
    rpy = x[..., ORIENTATION]
    R = body_to_world_rotation(rpy)
    E = euler_rate_matrix(rpy)
    v, w, a = x[..., LINEAR_VELOCITY], x[..., ANGULAR_VELOCITY], x[..., LINEAR_ACCELERATION]
    out = x.copy()
    displacement = v * dt + 0.5 * dt * dt * a
    out[..., POSITION] += np.einsum("...ij,...j->...i", R, displacement)
    out[..., ORIENTATION] = wrap_angle(rpy + dt * np.einsum("...ij,...j->...i", E, w))
    out[..., LINEAR_VELOCITY] += dt * a
    if validate:
        finite_result(out, "x", "the predicted state")
    return out


class _JacobianBlocks(NamedTuple):
    """The non-identity blocks of the transition Jacobian (see :func:`transition_jacobian`)."""

    d_position_d_rpy: FloatArray  # (..., 3, 3)
    rotation_dt: FloatArray  # R dt (..., 3, 3): d position / d v; half of it times dt is d/da
    d_rpy_d_rpy: FloatArray  # I + dt d(E omega)/d(rpy) (..., 3, 3)
    euler_rate_dt: FloatArray  # E dt (..., 3, 3): d rpy / d omega


def _jacobian_blocks(x: FloatArray, dt: float) -> _JacobianBlocks:
    r, p, y = x[..., 3], x[..., 4], x[..., 5]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    _check_pitch(cp, "x")
    u = x[..., LINEAR_VELOCITY] * dt + 0.5 * dt * dt * x[..., LINEAR_ACCELERATION]
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    batch = x.shape[:-1]

    # d(R u)/d(roll, pitch, yaw), differentiating the entries of body_to_world_rotation.
    dp = np.empty((*batch, 3, 3))
    dp[..., 0, 0] = (cy * sp * cr + sy * sr) * uy + (-cy * sp * sr + sy * cr) * uz
    dp[..., 1, 0] = (sy * sp * cr - cy * sr) * uy + (-sy * sp * sr - cy * cr) * uz
    dp[..., 2, 0] = cp * cr * uy - cp * sr * uz
    dp[..., 0, 1] = -cy * sp * ux + cy * cp * sr * uy + cy * cp * cr * uz
    dp[..., 1, 1] = -sy * sp * ux + sy * cp * sr * uy + sy * cp * cr * uz
    dp[..., 2, 1] = -cp * ux - sp * sr * uy - sp * cr * uz
    dp[..., 0, 2] = -sy * cp * ux + (-sy * sp * sr - cy * cr) * uy + (-sy * sp * cr + cy * sr) * uz
    dp[..., 1, 2] = cy * cp * ux + (cy * sp * sr - sy * cr) * uy + (cy * sp * cr + sy * sr) * uz
    dp[..., 2, 2] = 0.0

    R = body_to_world_rotation(x[..., ORIENTATION])
    E = euler_rate_matrix(x[..., ORIENTATION])

    # d(rpy + E(r, p) omega dt)/d(roll, pitch, yaw); E does not depend on yaw.
    wp, wy = x[..., 10], x[..., 11]
    a = sr * wp + cr * wy  # appears in every pitch derivative
    b = cr * wp - sr * wy  # d a / d roll
    sec2 = 1.0 / (cp * cp)
    da = np.zeros((*batch, 3, 3))
    da[..., 0, 0] = 1.0 + dt * b * sp / cp
    da[..., 0, 1] = dt * a * sec2
    da[..., 1, 0] = -dt * a
    da[..., 1, 1] = 1.0
    da[..., 2, 0] = dt * b / cp
    da[..., 2, 1] = dt * a * sp * sec2
    da[..., 2, 2] = 1.0
    return _JacobianBlocks(dp, R * dt, da, E * dt)


def transition_jacobian(x: ArrayLike, dt: float, *, validate: bool = True) -> FloatArray:
    """The exact Jacobian ``F = df/dx`` of :func:`transition` at ``x``, shape (..., 15, 15).

    This is ``F(k-1|k-1)`` of eqs 6.3 and 6.6 (robot_localization's analytic
    ``transferFunctionJacobian``). Its non-identity blocks::

        dp/drpy   = d(R u)/drpy,  u = v dt + a dt^2 / 2     dp/dv = R dt    dp/da = R dt^2 / 2
        drpy/drpy = I + dt d(E omega)/d(roll, pitch)         drpy/domega = E dt
        dv/da     = I dt

    The angle wrap has derivative 1 wherever it is differentiable and is ignored.

    Raises
    ------
    Same as :func:`transition`.
    """
    validate = as_bool(validate, "validate")
    if validate:
        x = _as_state(x)
        dt = _as_dt(dt)
    else:
        x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        F1 = _single_model(x, dt, jacobian=True)[1]
        assert F1 is not None
        if validate:
            finite_result(F1, "x", "the transition Jacobian")
        return F1
    blocks = _jacobian_blocks(x, dt)
    F = np.zeros((*x.shape[:-1], STATE_SIZE, STATE_SIZE))
    F[..., range(STATE_SIZE), range(STATE_SIZE)] = 1.0
    F[..., POSITION, ORIENTATION] = blocks.d_position_d_rpy
    F[..., POSITION, LINEAR_VELOCITY] = blocks.rotation_dt
    F[..., POSITION, LINEAR_ACCELERATION] = 0.5 * dt * blocks.rotation_dt
    F[..., ORIENTATION, ORIENTATION] = blocks.d_rpy_d_rpy
    F[..., ORIENTATION, ANGULAR_VELOCITY] = blocks.euler_rate_dt
    F[..., LINEAR_VELOCITY, LINEAR_ACCELERATION] = dt * np.eye(3)
    if validate:
        finite_result(F, "x", "the transition Jacobian")
    return F


# ----------------------------------------------------------------------- predict (6.5-6.6)


def _symmetrize(P: FloatArray) -> FloatArray:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def predict(
    x: ArrayLike,
    P: ArrayLike,
    dt: float,
    Q: ArrayLike,
    *,
    q_convention: QConvention,
    validate: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """The EKF prediction of eqs 6.5-6.6: ``x <- f(x, dt)``, ``P <- F P F^T + Q_k``.

    ``F`` is :func:`transition_jacobian` at the *a-posteriori* state ``x(k-1|k-1)``.

    Parameters
    ----------
    x, P:
        State(s) (..., 15) and covariance(s) (..., 15, 15), symmetric positive
        semi-definite.
    dt:
        Step [s], finite and >= 0.
    Q:
        Process noise, (15, 15) or (..., 15, 15), symmetric positive semi-definite.
    q_convention:
        ``"per_step"``: ``Q_k = Q`` whatever ``dt`` (thesis eq 6.6);
        ``"rate"``: ``Q_k = dt * Q`` (robot_localization's ``predict``, Q is a rate in
        [unit^2 / s]). No default: the two differ by a factor ``dt``, so the caller must
        say which one its ``Q`` means.
    validate:
        Check every argument (shapes, finiteness, symmetry and positive
        semi-definiteness). Turn off only in a hot loop whose inputs are known valid.

    Returns
    -------
    x, P:
        The a-priori state ``x(k|k-1)`` (angles wrapped) and covariance ``P(k|k-1)``,
        symmetrized (``(P + P^T)/2``) so that round-off never makes it asymmetric.
    """
    validate = as_bool(validate, "validate")
    q_convention = _as_q_convention(q_convention)  # type: ignore[assignment]
    if validate:
        x = _as_state(x)
        dt = _as_dt(dt)
        P = _as_covariance(P, "P", STATE_SIZE, x.shape[:-1])
        Q = _as_covariance(Q, "Q", STATE_SIZE, x.shape[:-1])
    else:
        x, P, Q = (np.asarray(a, dtype=np.float64) for a in (x, P, Q))
    if x.ndim == 1:
        x_pred, F = _single_model(x, dt, jacobian=True)
        assert F is not None
    else:
        F = transition_jacobian(x, dt, validate=False)
        x_pred = transition(x, dt, validate=False)
    Q_k = Q if q_convention == "per_step" else dt * Q
    if F.ndim == 2:
        FPFt = F @ P @ F.T
    else:
        # For stacks of small matrices einsum's contraction path beats matmul's loop.
        FPFt = np.einsum("...ij,...jk,...lk->...il", F, P, F, optimize=True)
    # (FPF^T + (FPF^T)^T) / 2 + Q_k, reusing F's memory (large batches are memory-bound).
    out = F if F.shape == FPFt.shape else None
    P_pred = np.add(FPFt, np.swapaxes(FPFt, -1, -2), out=out)
    P_pred *= 0.5
    P_pred += Q_k
    if validate:
        # Finite but extreme inputs (1e300 m/s, dt = 1e300 s) overflow: raise, never inf.
        finite_result(x_pred, "x", "the predicted state")
        finite_result(P_pred, "P", "the predicted covariance")
    return x_pred, P_pred


# ------------------------------------------------------------------------ update (6.7-6.9)


class UpdateResult(NamedTuple):
    """What :func:`update` returns; batched fields have the batch shape of the state.

    Attributes
    ----------
    x, P:
        A-posteriori state ``x(k|k)`` (..., 15) and covariance ``P(k|k)`` (..., 15, 15);
        equal to the inputs where the measurement was rejected by the gate.
    innovation:
        ``nu = z - h(x(k|k-1))`` (..., m), angle entries wrapped to (-pi, pi].
    S:
        Innovation covariance ``H P H^T + R`` (..., m, m).
    nis:
        Normalized innovation squared ``nu^T S^-1 nu`` (...,): chi-square with m degrees of
        freedom when the filter is consistent; its square root is the Mahalanobis distance.
    accepted:
        Whether the measurement passed the gate (...,) (always true without a gate).
    """

    x: FloatArray
    P: FloatArray
    innovation: FloatArray
    S: FloatArray
    nis: FloatArray
    accepted: NDArray[np.bool_]


_NOT_POSITIVE_DEFINITE_S = (
    "the innovation covariance H P H^T + R is not positive definite: "
    "the measurement cannot be weighed"
)


def _cholesky(S: FloatArray) -> FloatArray:
    try:
        return np.asarray(np.linalg.cholesky(S), dtype=np.float64)
    except np.linalg.LinAlgError:
        raise DegenerateGeometryError("R", _NOT_POSITIVE_DEFINITE_S) from None


def _spd_inverse(S: FloatArray) -> FloatArray:
    """``S^-1`` for symmetric positive-definite ``S`` (..., m, m), by Cholesky ``S = C C^T``.

    ``S^-1 = C^-T C^-1``, with ``C^-1`` by forward substitution vectorized over the batch:
    for the small m of a measurement and thousands of filters this is several times faster
    than one LAPACK call per filter (``numpy.linalg.inv``/``solve`` loop over the batch).

    Raises
    ------
    DegenerateGeometryError
        ``S`` is not positive definite (``R`` named: it is what the caller controls).
    """
    chol = _cholesky(S)
    m = S.shape[-1]
    c = np.moveaxis(chol, (-2, -1), (0, 1))  # c[i][j] is the batch of C_ij
    inv_diag = [1.0 / c[i, i] for i in range(m)]
    ci = np.zeros_like(c)  # C^-1, lower triangular
    for j in range(m):
        ci[j, j] = inv_diag[j]
        for i in range(j + 1, m):
            acc = c[i, j] * ci[j, j]
            for k in range(j + 1, i):
                acc = acc + c[i, k] * ci[k, j]
            ci[i, j] = -acc * inv_diag[i]
    inv_c = np.moveaxis(ci, (0, 1), (-2, -1))
    return np.asarray(np.swapaxes(inv_c, -1, -2) @ inv_c, dtype=np.float64)


def _update_single(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    idx: tuple[int, ...],
    gate: float | None,
) -> UpdateResult:
    """:func:`update` for one filter: the same equations with the fewest numpy calls.

    For a single 15-state filter numpy's per-call overhead dominates, so angles are wrapped
    in scalar arithmetic and one LAPACK solve gives both ``S^-1 H P`` and ``S^-1 nu``.
    The tests check it against the batched path and against filterpy.
    """
    ix = np.asarray(idx)
    innovation = z - x.take(ix)
    for j, i in enumerate(idx):
        if 3 <= i <= 5:  # ANGLE_INDICES
            innovation[j] = _wrap_scalar(float(innovation[j]))
    HP = P.take(ix, axis=0)  # H P, (m, 15)
    S = HP.take(ix, axis=1) + R  # a selection of symmetric P is exactly symmetric
    rhs = np.empty((len(idx), STATE_SIZE + 1))
    rhs[:, :STATE_SIZE] = HP
    rhs[:, STATE_SIZE] = innovation
    # LAPACK dposv: Cholesky factorization and solve in one call; info > 0 means S is not
    # positive definite. One solve gives S^-1 H P and S^-1 nu.
    _, sol, info = _lapack.dposv(S, rhs)
    if info != 0:
        _cholesky(S)  # raises the typed error when S is not positive definite
        raise DegenerateGeometryError("R", f"LAPACK dposv failed (info {info})")
    Lt = sol[:, :STATE_SIZE]  # L^T = S^-1 H P
    nis = float(innovation @ sol[:, STATE_SIZE])
    accepted = gate is None or nis < gate * gate
    if not accepted:
        return UpdateResult(x.copy(), P.copy(), innovation, S, np.asarray(nis), np.asarray(False))
    L = Lt.T
    x_new = x + L @ innovation
    for i in (3, 4, 5):
        x_new[i] = _wrap_scalar(float(x_new[i]))
    # Joseph form (6.8), factored as in the batched code: (A P) A^T + L R L^T.
    AP = P - L @ HP  # A P = (I - L H) P
    P_new = AP - AP.take(ix, axis=1) @ Lt  # (A P)(I - H^T L^T)
    P_new += (L @ R) @ Lt
    P_new += P_new.T
    P_new *= 0.5
    return UpdateResult(x_new, P_new, innovation, S, np.asarray(nis), np.asarray(True))


def update(
    x: ArrayLike,
    P: ArrayLike,
    z: ArrayLike,
    R: ArrayLike,
    indices: Sequence[int],
    *,
    gate: float | None = None,
    validate: bool = True,
) -> UpdateResult:
    """The EKF correction of eqs 6.7-6.9 in Joseph form, for a measurement of a state subset.

    ``h(x) = x[indices]`` (every sensor of the thesis measures state entries directly:
    marker poses, Wi-Fi positions, IMU rates and accelerations; see
    :data:`MEASUREMENT_INDICES`), so ``H`` is the selection matrix and the same at every
    state. With ``x, P`` the a-priori ``x(k|k-1), P(k|k-1)``::

        nu = z - H x                   (6.7, angle entries wrapped to (-pi, pi])
        S  = H P H^T + R
        L  = P H^T S^-1                (6.9, n x m)
        x  <- x + L nu                 (6.7, angles wrapped)
        P  <- (I - L H) P (I - L H)^T + L R L^T     (6.8, Joseph form)

    Departures from the print (errata): 6.7 evaluates ``H`` at ``x(k-1|k-1)``; it is
    ``x(k|k-1)``. 6.9's ``L`` is n x m, not n x n. Angles in the innovation are wrapped.

    Parameters
    ----------
    x, P:
        A-priori state(s) (..., 15) and covariance(s) (..., 15, 15).
    z:
        Measurement (..., m) of the entries ``indices``, finite. NaN is rejected here;
        :class:`Filter` drops NaN entries first, as robot_localization does.
    R:
        Measurement covariance (m, m) or (..., m, m), symmetric positive semi-definite
        with ``H P H^T + R`` positive definite.
    indices:
        The m distinct state indices measured, in the order of ``z``.
    gate:
        Mahalanobis-distance threshold: a measurement with ``nu^T S^-1 nu >= gate^2`` is
        rejected and leaves ``x, P`` unchanged (robot_localization's
        ``*_rejection_threshold``). ``None`` accepts everything.
    validate:
        Check every argument. Turn off only in a hot loop whose inputs are known valid.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        Bad argument (named in the error), including indices outside the state.
    DegenerateGeometryError
        ``H P H^T + R`` is singular (``R`` named).
    """
    validate = as_bool(validate, "validate")
    if validate:
        idx = _as_indices(indices)
        m = len(idx)
        x = _as_state(x)
        P = _as_covariance(P, "P", STATE_SIZE, x.shape[:-1])
        z = as_array(z, "z", (..., m))
        try:
            if z.ndim > 1 and x.ndim > 1:  # a single z or x broadcasts against any batch
                np.broadcast_shapes(z.shape[:-1], x.shape[:-1])
        except ValueError:
            raise ShapeError(
                "z", f"batch shape {z.shape[:-1]} does not match the state's {x.shape[:-1]}"
            ) from None
        R = _as_covariance(R, "R", m, x.shape[:-1])
        if gate is not None:
            gate = as_positive(gate, "gate")
    else:
        idx = tuple(indices)
        m = len(idx)
        x, P, z, R = (np.asarray(a, dtype=np.float64) for a in (x, P, z, R))
    if x.ndim == 1 and P.ndim == 2 and z.ndim == 1 and R.ndim == 2:
        return _checked_update(_update_single(x, P, z, R, idx, gate), validate)
    batch = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], z.shape[:-1], R.shape[:-2])
    if x.shape[:-1] != batch:
        x = np.broadcast_to(x, (*batch, STATE_SIZE))
    if P.shape[:-2] != batch:
        P = np.broadcast_to(P, (*batch, STATE_SIZE, STATE_SIZE))
    ix = np.asarray(idx)

    innovation = z - x.take(ix, axis=-1)
    angle_cols = [j for j, i in enumerate(idx) if i in ANGLE_INDICES]
    if angle_cols:
        innovation[..., angle_cols] = wrap_angle(innovation[..., angle_cols])
    HP = P.take(ix, axis=-2)  # H P: rows ix of P, (..., m, 15)
    S = HP.take(ix, axis=-1) + R  # H P H^T + R (a selection of symmetric P is symmetric)
    S_inv = _spd_inverse(S)
    Lt = S_inv @ HP  # L^T = S^-1 H P, since S and P are symmetric
    S_inv_nu = (S_inv @ innovation[..., None])[..., 0]
    L = np.ascontiguousarray(np.swapaxes(Lt, -1, -2))  # L = P H^T S^-1, (..., 15, m)
    nis = np.sum(innovation * S_inv_nu, axis=-1)

    x_new = x + (L @ innovation[..., None])[..., 0]
    x_new[..., ORIENTATION] = wrap_angle(x_new[..., ORIENTATION])
    # Joseph form (6.8) with A = I - L H, factored through H being a selection:
    #   A P A^T + L R L^T = (A P) - (A P)[:, idx] L^T + (L R) L^T,  A P = P - L (H P),
    # exact for any gain L (no optimal-gain simplification), with 15 x m x 15 products
    # instead of 15^3 ones. Kept factored, not expanded into A P - (P H^T - L S) L^T: with
    # a huge prior (1e10 and up) the expanded form subtracts numbers of the prior's size
    # and loses the posterior's digits (at 1e16 it returns 0 for a variance of R).
    AP = L @ HP
    np.subtract(P, AP, out=AP)
    P_new = AP - AP.take(ix, axis=-1) @ Lt
    P_new += (L @ R) @ Lt
    P_new = P_new + np.swapaxes(P_new, -1, -2)
    P_new *= 0.5

    accepted = np.ones(batch, dtype=bool) if gate is None else nis < gate * gate
    if gate is not None and not accepted.all():
        x_new = np.where(accepted[..., None], x_new, x)
        P_new = np.where(accepted[..., None, None], P_new, P)
    return _checked_update(UpdateResult(x_new, P_new, innovation, S, nis, accepted), validate)


def _checked_update(result: UpdateResult, validate: bool) -> UpdateResult:
    """``result``, unless finite but extreme inputs (1e300 m, a 1e-300 variance) made any of
    it overflow: then the value-too-large error naming what the caller can change."""
    if validate:
        finite_result(result.x, "z", "the updated state")
        finite_result(result.P, "R", "the updated covariance")
        finite_result(result.nis, "R", "the normalized innovation squared")
    return result


# ------------------------------------------------------------- initialization, 2D mode


def initialize_from_measurement(
    x: ArrayLike, P: ArrayLike, z: ArrayLike, R: ArrayLike, indices: Sequence[int]
) -> tuple[FloatArray, FloatArray]:
    """Copy a measurement into the state and covariance, as robot_localization does first.

    ``x[indices] = z`` (angles wrapped), ``P[indices, indices] = R`` and the
    cross-covariances between measured and unmeasured entries are set to zero (so ``P``
    stays positive semi-definite); unmeasured entries keep their values. Single filter or
    batch, like :func:`update`.
    """
    idx = _as_indices(indices)
    x = _as_state(x)
    P = _as_covariance(P, "P", STATE_SIZE, x.shape[:-1])
    z = as_array(z, "z", (..., len(idx)))
    R = _as_covariance(R, "R", len(idx), x.shape[:-1])
    batch = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], z.shape[:-1], R.shape[:-2])
    x_new = np.broadcast_to(x, (*batch, STATE_SIZE)).copy()
    P_new = np.broadcast_to(P, (*batch, STATE_SIZE, STATE_SIZE)).copy()
    ix = np.asarray(idx)
    x_new[..., ix] = z
    x_new[..., ORIENTATION] = wrap_angle(x_new[..., ORIENTATION])
    P_new[..., ix, :] = 0.0
    P_new[..., :, ix] = 0.0
    P_new[..., ix[:, None], ix[None, :]] = R
    return x_new, P_new


def two_d_pseudo_measurement() -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """robot_localization's ``two_d_mode`` measurement: ``(z, R, indices)``.

    Zeros for z, roll, pitch, vz, vroll, vpitch, az (:data:`TWO_D_INDICES`) with variance
    :data:`TWO_D_VARIANCE` each, fused with every measurement so the filter stays planar
    (thesis ch. 8 evaluates x, y, yaw only).
    """
    m = len(TWO_D_INDICES)
    return np.zeros(m), TWO_D_VARIANCE * np.eye(m), TWO_D_INDICES


# --------------------------------------------------------------------- filter over time


@dataclass(frozen=True)
class Measurement:
    """One timestamped measurement of state entries, for :class:`Filter`.

    Attributes
    ----------
    time:
        Time stamp [s].
    z:
        Values (m,) of the state entries ``indices``, in SI units; NaN entries are dropped.
    R:
        Covariance (m, m), symmetric positive semi-definite.
    indices:
        The measured state indices (:data:`MEASUREMENT_INDICES` has the thesis's sensors).
    kind:
        A label kept in the estimate history (``"marker_pose"``, ``"wifi_position"``,
        ``"imu"`` or anything else).
    """

    time: float
    z: tuple[float, ...]
    R: tuple[tuple[float, ...], ...]
    indices: tuple[int, ...]
    kind: str = "custom"

    @classmethod
    def of_kind(cls, kind: str, time: float, z: ArrayLike, R: ArrayLike) -> Measurement:
        """A measurement of one of the thesis's sensors (:data:`MEASUREMENT_INDICES`).

        ``"marker_pose"``: z = (x, y, z, roll, pitch, yaw) from the markers (ch. 4);
        ``"wifi_position"``: z = (x, y, z) from trilateration (ch. 5);
        ``"imu"``: z = (vroll, vpitch, vyaw, ax, ay, az), body frame, gravity removed
        (:func:`reference.imu.remove_gravity`).
        """
        if kind not in MEASUREMENT_INDICES:
            raise InvalidArgumentError(
                "kind", f"unknown measurement kind {kind!r}; known: {sorted(MEASUREMENT_INDICES)}"
            )
        return cls.create(time, z, R, MEASUREMENT_INDICES[kind], kind=kind)

    @classmethod
    def create(
        cls,
        time: float,
        z: ArrayLike,
        R: ArrayLike,
        indices: Sequence[int],
        *,
        kind: str = "custom",
    ) -> Measurement:
        """Validate and build a measurement (NaN allowed in ``z``; it is dropped later)."""
        return cls(time, z, R, indices, kind)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        # Validated however it is built (create, of_kind or the constructor itself).
        t = float(as_array(self.time, "time", ()))
        idx = _as_indices(self.indices)
        zz = as_array(self.z, "z", (len(idx),), finite=False)
        if np.any(np.isinf(zz)):
            raise NonFiniteError("z", "contains infinity (NaN entries are dropped, inf is not)")
        RR = as_array(self.R, "R", (len(idx), len(idx)), finite=False)
        finite = np.isfinite(zz)
        # Only the rows/columns of finite entries are fused, so only they must be valid.
        _check_finite_psd(RR[np.ix_(finite, finite)], "R")
        if not isinstance(self.kind, str):
            raise InvalidArgumentError("kind", f"expected a name, got {self.kind!r:.30}")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "z", tuple(float(v) for v in zz))
        object.__setattr__(self, "R", tuple(tuple(map(float, r)) for r in RR))
        object.__setattr__(self, "indices", idx)


def _check_finite_psd(R: FloatArray, name: str) -> None:
    if not np.all(np.isfinite(R)):
        raise NonFiniteError(name, "contains NaN or infinity for a finite measurement entry")
    _check_psd(R, name)


@dataclass(frozen=True)
class EstimateRecord:
    """One entry of :attr:`Filter.history`: the estimate after a measurement.

    ``settled`` is false during the settling time after the first measurement (the thesis
    starts its statistics after the EKF's 2-3 s initialization, ch. 8.1.1).
    """

    time: float
    x: FloatArray
    P: FloatArray
    kind: str
    accepted: bool
    nis: float
    settled: bool


@dataclass
class Filter:
    """The 15-state EKF over time: feed timestamped measurements, read the estimate history.

    Each :meth:`process` predicts from the filter time to the measurement's time
    (:func:`predict`) and fuses it (:func:`update`), like robot_localization's
    ``ekf_localization_node`` without its history smoothing. Measurements may be of several
    kinds (:class:`Measurement`).

    Choices, all documented departures or thesis choices:

    - **Time order.** A measurement older than the filter time by more than
      ``time_tolerance`` raises :class:`~reference.errors.InvalidArgumentError` naming
      ``measurement.time``; one older by at most the tolerance is fused at the filter time
      (``dt = 0``).
    - **NaN entries** of ``z`` are dropped per entry (robot_localization); a measurement
      with no finite entry is recorded as not accepted.
    - **Variance floor.** Measurement variances below
      :data:`MINIMUM_MEASUREMENT_VARIANCE` are raised to it (robot_localization).
    - **Initialization.** With ``initialize_from_first_measurement`` the first measurement
      is copied into the state and covariance (:func:`initialize_from_measurement`) as
      robot_localization does, instead of being fused into ``x0, P0``. The thesis's
      "initialization time of about 2-3 s" (ch. 8.1.1) is ``settling_time``: estimates
      within it are flagged ``settled=False`` in the history and left out of
      :meth:`settled_history`.
    - **2D mode** (``two_d_mode``): every measurement is fused together with
      :func:`two_d_pseudo_measurement` (z, roll, pitch, vz, vroll, vpitch, az = 0 with
      variance 1e-6), replacing any of those entries the measurement itself carries.
    """

    x0: ArrayLike
    P0: ArrayLike
    Q: ArrayLike
    q_convention: QConvention
    t0: float | None = None
    two_d_mode: bool = False
    initialize_from_first_measurement: bool = False
    gate: float | None = None
    settling_time: float = 0.0
    time_tolerance: float = 0.0
    x: FloatArray = field(init=False)
    P: FloatArray = field(init=False)
    time: float | None = field(init=False)
    history: list[EstimateRecord] = field(init=False, default_factory=list)
    _first_time: float | None = field(init=False, default=None)
    _initialized: bool = field(init=False, default=True)

    def __post_init__(self) -> None:
        self.x = _as_state(self.x0, "x0")
        if self.x.shape != (STATE_SIZE,):
            raise ShapeError("x0", f"expected shape (15,), got {self.x.shape}")
        self.x = self.x.copy()
        self.x[ORIENTATION] = wrap_angle(self.x[ORIENTATION])
        self.P = _as_covariance(self.P0, "P0", STATE_SIZE)
        if self.P.shape != (STATE_SIZE, STATE_SIZE):
            raise ShapeError("P0", f"expected shape (15, 15), got {self.P.shape}")
        self.Q = _as_covariance(self.Q, "Q", STATE_SIZE)
        if np.shape(self.Q) != (STATE_SIZE, STATE_SIZE):
            raise ShapeError("Q", f"expected shape (15, 15), got {np.shape(self.Q)}")
        self.q_convention = _as_q_convention(self.q_convention)  # type: ignore[assignment]
        # Real bools only: the string "False" is truthy and would turn the mode on.
        self.two_d_mode = as_bool(self.two_d_mode, "two_d_mode")
        self.initialize_from_first_measurement = as_bool(
            self.initialize_from_first_measurement, "initialize_from_first_measurement"
        )
        if self.gate is not None:
            self.gate = as_positive(self.gate, "gate")
        self.settling_time = as_positive(self.settling_time, "settling_time", allow_zero=True)
        self.time_tolerance = as_positive(self.time_tolerance, "time_tolerance", allow_zero=True)
        self.time = None if self.t0 is None else float(as_array(self.t0, "t0", ()))
        self._initialized = not self.initialize_from_first_measurement

    def _prepare(self, m: Measurement) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
        z = np.asarray(m.z, dtype=np.float64)
        R = np.asarray(m.R, dtype=np.float64)
        keep = np.isfinite(z)
        z, R = z[keep], R[np.ix_(keep, keep)]
        idx = tuple(i for i, k in zip(m.indices, keep, strict=True) if k)
        if idx:
            d = np.arange(len(idx))
            R = R.copy()
            R[d, d] = np.maximum(R[d, d], MINIMUM_MEASUREMENT_VARIANCE)
        if self.two_d_mode:
            z2, R2, idx2 = two_d_pseudo_measurement()
            own = [j for j, i in enumerate(idx) if i not in idx2]
            z = np.concatenate([z[own], z2])
            R = np.block(
                [
                    [R[np.ix_(own, own)], np.zeros((len(own), len(idx2)))],
                    [np.zeros((len(idx2), len(own))), R2],
                ]
            )
            idx = tuple(idx[j] for j in own) + idx2
        return z, R, idx

    def process(self, measurement: Measurement) -> EstimateRecord:
        """Predict to ``measurement.time``, fuse the measurement, append and return the record.

        Raises
        ------
        InvalidArgumentError
            ``measurement.time`` is older than the filter time by more than
            ``time_tolerance`` (out of order), or ``measurement`` is not a
            :class:`Measurement`.
        """
        if not isinstance(measurement, Measurement):
            raise InvalidArgumentError(
                "measurement", f"expected a Measurement, got {type(measurement).__name__}"
            )
        t = measurement.time
        if self.time is None:
            self.time = t
        dt = t - self.time
        if dt < 0:
            if -dt > self.time_tolerance:
                raise InvalidArgumentError(
                    "measurement.time",
                    f"out of order: {t!r} s is {-dt:.6g} s older than the filter time "
                    f"{self.time!r} s (tolerance {self.time_tolerance:g} s)",
                )
            dt = 0.0  # within tolerance: fused at the filter time
        if self._first_time is None:
            self._first_time = t
        z, R, idx = self._prepare(measurement)
        before = self.x, self.P, self.time
        accepted, nis = False, float("nan")
        if idx and not self._initialized:
            self.x, self.P = initialize_from_measurement(self.x, self.P, z, R, idx)
            self._initialized = True
            self.time = max(self.time, t)
            accepted, nis = True, 0.0
        else:
            if dt > 0:
                self.x, self.P = predict(
                    self.x, self.P, dt, self.Q, q_convention=self.q_convention, validate=False
                )
                self.time = t
            if idx:
                res = update(self.x, self.P, z, R, idx, gate=self.gate, validate=False)
                self.x, self.P = res.x, res.P
                accepted, nis = bool(res.accepted), float(res.nis)
        # The steps ran unvalidated (the filter's own state is known valid): check that
        # extreme but finite measurements did not overflow it.
        if not (np.isfinite(self.x).all() and np.isfinite(self.P).all()):
            self.x, self.P, self.time = before
            finite_result(np.array(np.nan), "measurement", "the filter state")
        record = EstimateRecord(
            time=self.time,
            x=self.x.copy(),
            P=self.P.copy(),
            kind=measurement.kind,
            accepted=accepted,
            nis=nis,
            settled=self.time - self._first_time >= self.settling_time,
        )
        self.history.append(record)
        return record

    def run(self, measurements: Iterable[Measurement]) -> list[EstimateRecord]:
        """Process a stream of measurements in order; return the records it added."""
        return [self.process(m) for m in measurements]

    def history_arrays(
        self, *, settled_only: bool = False
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The history as arrays: times (K,), states (K, 15), covariances (K, 15, 15)."""
        records = self.settled_history() if settled_only else self.history
        if not records:
            return np.zeros(0), np.zeros((0, STATE_SIZE)), np.zeros((0, STATE_SIZE, STATE_SIZE))
        return (
            np.array([r.time for r in records]),
            np.stack([r.x for r in records]),
            np.stack([r.P for r in records]),
        )

    def settled_history(self) -> list[EstimateRecord]:
        """The records after the settling time (what the thesis's statistics use)."""
        return [r for r in self.history if r.settled]

    def predict_to(self, time: float) -> tuple[FloatArray, FloatArray]:
        """The prediction at ``time`` (>= filter time) without changing the filter."""
        if self.time is None:
            return self.x.copy(), self.P.copy()
        dt = float(as_array(time, "time", ())) - self.time
        if dt < 0:
            raise InvalidArgumentError("time", f"{time!r} s is before the filter time")
        try:
            return predict(self.x, self.P, dt, self.Q, q_convention=self.q_convention)
        except NonFiniteError:  # the filter's own state is finite: the step is too long
            raise NonFiniteError("time", "value too large: the prediction overflows") from None


# ------------------------------------------------- many filters at once (the fast path)
#
# :func:`predict` and :func:`update` above are the reference form. On a Monte Carlo batch
# their time goes to numpy overhead on stacks of small products (a three-operand einsum for
# F P F^T, an inverse looped over the filters), to memory traffic (1e4 covariances are
# 18 MB, far more than a core's 2 MB L2 cache) and to fresh allocations. :class:`BatchFilter`
# computes the same equations with the floating-point operations only reordered:
#
# - **Chunks.** The batch is stepped in chunks of ``chunk`` filters; the fused
#   :meth:`BatchFilter.step` runs a chunk's predict and update back to back, so the
#   covariances cross main memory once per step, into preallocated buffers.
# - **Contiguous BLAS products.** Every batched product has C-contiguous operands
#   (numpy's matmul calls BLAS per matrix only then): ``F`` and ``F^T`` are written
#   directly, ``L`` and ``L^T`` each come from their own product. ``F`` differs from the
#   identity only in rows 0-5; its constant part is kept across steps of equal ``dt``.
# - **Entry-wise small algebra.** The state model, the Jacobian entries and ``S^-1``
#   (Cholesky, forward substitution, ``G^-T G^-1``) are written out over the entries, each
#   a contiguous vector over the chunk (numpy's LAPACK calls would loop over the filters).
#
# Measured speed: docs/performance.md (about 1.7x the plain batched functions and 13x a Python
# loop of filterpy filters on the 2-core AMD machine of 2026-12-17). Where the time goes, per
# filter-step: the three
# 15 x 6 x 15 products of the Joseph form and the two 15 x 15 x 15 products of F P F^T
# (BLAS called once per 15 x 15 matrix: its per-call overhead, not the arithmetic, is most
# of it), the state model and Jacobian entries, S^-1, and the transposing additions that
# symmetrize. Going further needs a fused per-filter kernel (numba or C), not numpy:
# ``BatchFilter(..., backend="numba")`` and ``"numba-soa"`` (reference/ekf_kernel.py) and
# ``"native"`` (C++, reference/ekf_native.py), all measured in docs/performance.md.
#
# The tests check the fast path against :func:`predict` and :func:`update` on random
# batches (angle wrapping, gating, shared and per-filter Q and R included), against
# filterpy, and on the Monte Carlo consistency run.

#: Default filters per chunk of :class:`BatchFilter`: numpy's per-call overhead (about
#: 1 us) is small against each call's work, and a chunk's arrays (about 15 KB per filter)
#: mostly stay in cache. Measured best between 256 and 1024 filters on a 2 MB-L2 Xeon.
BATCH_CHUNK = 512


def _transition_and_jacobian_chunk(
    x: FloatArray, dt: float, F: FloatArray, FT: FloatArray
) -> FloatArray:
    """:func:`transition` of a chunk ``x`` (C, 15); its Jacobian goes into ``F`` and ``F^T``
    into ``FT`` (both (C, 15, 15), written directly: batched products skip BLAS for
    transposed views, and a transposing copy costs as much as a product).

    ``F`` and ``FT`` must hold :func:`_constant_jacobian` and its transpose; the
    state-dependent entries of rows 0-5 are written over them. The entries are those of
    ``_jacobian_blocks``, computed on the transposed chunk (each state entry a contiguous
    vector over the filters) with the sines and cosines shared by state and Jacobian.
    """
    xt = np.ascontiguousarray(x.T)  # (15, C)
    r, p, y = xt[3], xt[4], xt[5]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    _check_pitch(cp, "x")
    h = 0.5 * dt * dt
    ux, uy, uz = (xt[6 + i] * dt + h * xt[12 + i] for i in range(3))
    spcr, spsr = sp * cr, sp * sr
    # R = Rz(yaw) Ry(pitch) Rx(roll), as body_to_world_rotation
    rot = (
        (cy * cp, cy * spsr - sy * cr, cy * spcr + sy * sr),
        (sy * cp, sy * spsr + cy * cr, sy * spcr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    sec = 1.0 / cp
    tp = sp * sec
    wr, wp, wy = xt[9], xt[10], xt[11]
    a = sr * wp + cr * wy
    b = cr * wp - sr * wy
    dt_a_sec2 = dt * a * sec * sec
    entries = {
        # d position / d(roll, pitch, yaw) = d(R u)/d rpy, u = v dt + a dt^2/2
        (0, 3): (cy * spcr + sy * sr) * uy + (sy * cr - cy * spsr) * uz,
        (0, 4): cy * (cp * (sr * uy + cr * uz) - sp * ux),
        (0, 5): -sy * cp * ux - (sy * spsr + cy * cr) * uy + (cy * sr - sy * spcr) * uz,
        (1, 3): (sy * spcr - cy * sr) * uy - (sy * spsr + cy * cr) * uz,
        (1, 4): sy * (cp * (sr * uy + cr * uz) - sp * ux),
        (1, 5): cy * cp * ux + (cy * spsr - sy * cr) * uy + (cy * spcr + sy * sr) * uz,
        (2, 3): cp * (cr * uy - sr * uz),
        (2, 4): -cp * ux - spsr * uy - spcr * uz,
        # d rpy / d rpy = I + dt d(E omega)/d(roll, pitch)
        (3, 3): 1.0 + dt * b * tp,
        (3, 4): dt_a_sec2,
        (4, 3): -dt * a,
        (5, 3): dt * b * sec,
        (5, 4): dt_a_sec2 * sp,
        # d rpy / d omega = E dt (E's first column (1, 0, 0) is constant)
        (3, 10): dt * sr * tp,
        (3, 11): dt * cr * tp,
        (4, 10): dt * cr,
        (4, 11): -dt * sr,
        (5, 10): dt * sr * sec,
        (5, 11): dt * cr * sec,
    }
    for i in range(3):
        for j in range(3):
            entries[i, 6 + j] = dt * rot[i][j]  # d position / d v = R dt
            entries[i, 12 + j] = h * rot[i][j]  # d position / d a = R dt^2 / 2
    F_entries, FT_entries = F.transpose(1, 2, 0), FT.transpose(1, 2, 0)
    for (i, j), value in entries.items():
        F_entries[i, j] = value
        FT_entries[j, i] = value

    out = xt.copy()
    for i in range(3):
        out[i] += rot[i][0] * ux + rot[i][1] * uy + rot[i][2] * uz
    out[3] = wrap_angle(r + dt * (wr + tp * a))
    out[4] = wrap_angle(p + dt * b)
    out[5] = wrap_angle(y + dt * a * sec)
    out[LINEAR_VELOCITY] += dt * xt[LINEAR_ACCELERATION]
    return np.ascontiguousarray(out.T)


def _constant_jacobian(dt: float) -> FloatArray:
    """The state-independent part of :func:`transition_jacobian` (15, 15): the identity,
    ``dv/da = dt I`` and ``d roll / d vroll = dt`` (E's first row starts with 1)."""
    F = np.eye(STATE_SIZE)
    F[LINEAR_VELOCITY, LINEAR_ACCELERATION] = dt * np.eye(3)
    F[3, 9] = dt
    return F


def _predict_chunk(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q_k: FloatArray,
    F: FloatArray,
    FT: FloatArray,
    P_out: FloatArray,
    *,
    symmetrize: bool = True,
) -> FloatArray:
    """:func:`predict` of a chunk: ``x`` (C, 15), ``P`` (C, 15, 15), ``Q_k`` (15, 15) or
    (C, 15, 15). ``F`` and ``FT`` (C, 15, 15) hold :func:`_constant_jacobian` and its
    transpose and receive the Jacobian; the covariance goes to ``P_out``; the predicted
    state is returned.

    ``P_out = F (P F^T) + Q_k``, two batched products with contiguous operands (BLAS),
    symmetrized as :func:`predict` does unless ``symmetrize`` is false (the fused
    :meth:`BatchFilter.step` symmetrizes once, after its update).
    """
    x_pred = _transition_and_jacobian_chunk(x, dt, F, FT)
    PFt = P @ FT
    if symmetrize:
        FPFt = F @ PFt
        np.add(FPFt, FPFt.transpose(0, 2, 1), out=P_out)
        P_out *= 0.5
    else:
        np.matmul(F, PFt, out=P_out)
    P_out += Q_k
    return x_pred


def _spd_inverse_entries(S: FloatArray) -> FloatArray:
    """``S^-1`` of each symmetric positive-definite (m, m) matrix of ``S`` (C, m, m).

    Cholesky ``S = G G^T`` (Cholesky-Crout, column by column), ``G^-1`` by forward
    substitution and ``S^-1 = G^-T G^-1``, the same steps as ``_spd_inverse`` written out
    over the entries, each a contiguous vector over the chunk: for m <= 15 and hundreds of
    filters this beats numpy's LAPACK calls, which loop over the filters.

    Raises
    ------
    DegenerateGeometryError
        Some ``S`` is not positive definite (``R`` named, as in :func:`update`).
    """
    m = S.shape[-1]
    s = np.ascontiguousarray(S.transpose(1, 2, 0))  # s[i, j]: entry (i, j) over the chunk
    G: list[list[FloatArray]] = [[] for _ in range(m)]  # G[i][j], j <= i
    inv_diag: list[FloatArray] = []  # 1 / G[j][j]
    for j in range(m):
        pivot = s[j, j].copy()
        for k in range(j):
            pivot -= G[j][k] * G[j][k]
        if not np.all(pivot > 0.0):  # also catches NaN
            raise DegenerateGeometryError("R", _NOT_POSITIVE_DEFINITE_S)
        G[j].append(np.sqrt(pivot))
        inv_diag.append(1.0 / G[j][j])
        for i in range(j + 1, m):
            acc = s[i, j].copy()
            for k in range(j):
                acc -= G[i][k] * G[j][k]
            acc *= inv_diag[j]
            G[i].append(acc)
    Gi: list[list[FloatArray]] = [[] for _ in range(m)]  # (G^-1)[i][j], j <= i
    for i in range(m):
        for j in range(i):
            acc = G[i][j] * Gi[j][j]
            for k in range(j + 1, i):
                acc += G[i][k] * Gi[k][j]
            acc *= -inv_diag[i]
            Gi[i].append(acc)
        Gi[i].append(inv_diag[i])
    out = np.empty_like(s)  # (G^-T G^-1)[i][j] = sum over k >= max(i, j) of Gi[k][i] Gi[k][j]
    for i in range(m):
        for j in range(i, m):
            acc = Gi[j][i] * Gi[j][j]
            for k in range(j + 1, m):
                acc += Gi[k][i] * Gi[k][j]
            out[i, j] = acc
            out[j, i] = acc
    return np.ascontiguousarray(out.transpose(2, 0, 1))


def _update_chunk(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    idx: tuple[int, ...],
    gate: float | None,
    P_out: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`update` of a chunk with the same algebra; the covariance goes to ``P_out``.

    Returns ``x, innovation, S, nis, accepted``. ``L`` and ``L^T`` are both formed by a
    product (``P H^T S^-1`` and ``S^-1 H P``, transposes of each other since ``P`` and
    ``S^-1`` are symmetric) so that every batched product has contiguous operands.
    """
    m = len(idx)
    if idx == tuple(range(idx[0], idx[0] + m)):  # a block of the state: views, no copies
        sel: slice | NDArray[np.intp] = slice(idx[0], idx[0] + m)
        HP, PHt = P[:, sel], P[:, :, sel]
        S = P[:, sel, sel] + R
    else:
        sel = np.asarray(idx)
        HP, PHt = P[:, sel], P[:, :, sel]
        S = HP[:, :, sel] + R
    innovation = z - x[:, sel]
    angle_cols = [j for j, i in enumerate(idx) if i in ANGLE_INDICES]
    if angle_cols:
        innovation[:, angle_cols] = wrap_angle(innovation[:, angle_cols])
    S_inv = _spd_inverse_entries(S)
    Lt = S_inv @ HP  # L^T = S^-1 H P (C, m, 15)
    L = PHt @ S_inv  # L = P H^T S^-1 (C, 15, m)
    S_inv_nu = np.einsum("nij,nj->ni", S_inv, innovation)
    nis = np.einsum("ni,ni->n", innovation, S_inv_nu)
    x_new = x + np.einsum("nij,nj->ni", L, innovation)
    x_new[:, ORIENTATION] = wrap_angle(x_new[:, ORIENTATION])
    # Joseph form (6.8) factored as in update: (A P) - (A P) H^T L^T + (L R) L^T with
    # A P = P - L H P (robust to huge priors, see update).
    AP = L @ HP
    np.subtract(P, AP, out=AP)
    AP -= AP[:, :, sel] @ Lt
    AP += (L @ R) @ Lt
    np.add(AP, AP.transpose(0, 2, 1), out=P_out)
    P_out *= 0.5
    accepted = np.ones(x.shape[0], dtype=bool) if gate is None else nis < gate * gate
    if not accepted.all():
        rejected = ~accepted
        x_new[rejected] = x[rejected]
        # unchanged, symmetrized: P may come unsymmetrized from the fused step's predict
        P_out[rejected] = _symmetrize(P[rejected])
    return x_new, innovation, S, nis, accepted


#: The engines ``BatchFilter(backend="auto")`` tries, fastest first. Measured
#: (docs/performance.md, a 2-core AVX2 AMD EPYC): on 1e4 filters the C++ engine steps about
#: 1.5x as fast as numba's struct-of-arrays kernel and 5x as fast as numpy, and a bank of
#: one filter 2.4x and 5x as fast; numba's kernel is 3-4x numpy on 1e4 filters.
_AUTO_ORDER = ("native", "numba-soa", "numpy")
_auto_choice: tuple[str, Any] | None = None
_auto_lock = threading.Lock()


def _compiled_backend(backend: str) -> tuple[str, Any]:
    """The name and module of ``BatchFilter``'s engine for ``backend`` (module ``None``
    for numpy). numba and a C++ compiler are optional: the backend's module is imported
    here, only when asked for, and a missing one is an ``ImportError`` that says so;
    ``"auto"`` picks the first engine of ``_AUTO_ORDER`` that works (not from the
    thesis: engine selection)."""
    if backend == "auto":
        return _auto_backend()
    if backend == "numpy":
        return backend, None
    if backend == "native":
        from reference import ekf_native

        ekf_native.library()  # built now, so that a missing compiler is reported here
        return backend, ekf_native
    if backend not in ("numba", "numba-soa"):
        raise InvalidArgumentError(
            "backend",
            f"must be 'auto', 'numpy', 'numba', 'numba-soa' or 'native', got {backend!r}",
        )
    try:
        from reference import ekf_kernel
    except ModuleNotFoundError as exc:
        if exc.name is None or not exc.name.startswith(("numba", "llvmlite")):
            raise
        raise ImportError(
            "BatchFilter(backend='numba') needs the optional package numba "
            "(pip install numba); backend='numpy' works without it"
        ) from exc
    return backend, ekf_kernel


def _auto_backend() -> tuple[str, Any]:
    """The first engine of ``_AUTO_ORDER`` that builds, loads and steps a filter, once
    per process. An engine that fails is skipped with a ``RuntimeWarning`` that says why;
    numpy, last, always works."""
    global _auto_choice
    with _auto_lock:
        if _auto_choice is not None:
            return _auto_choice
        failures = []
        choice: tuple[str, Any] = ("numpy", None)
        for name in _AUTO_ORDER[:-1]:
            try:
                engine = _compiled_backend(name)
                # a first step: numba compiles its kernels then, and fails then if it does
                probe = BatchFilter(np.zeros((1, STATE_SIZE)), np.eye(STATE_SIZE), backend=name)  # type: ignore[arg-type]
                probe.step(0.1, np.eye(STATE_SIZE), np.zeros(3), np.eye(3), (0, 1, 2),
                           q_convention="rate")  # fmt: skip
            except Exception as exc:  # any failure: "auto" must work wherever numpy does
                failures.append(f"{name!r}: {exc}")
                continue
            choice = engine
            break
        if failures:
            warnings.warn(
                f"BatchFilter(backend='auto') uses {choice[0]!r}; not available: "
                + "; ".join(failures),
                RuntimeWarning,
                stacklevel=4,
            )
        _auto_choice = choice
        return choice


class BatchUpdate(NamedTuple):
    """What :meth:`BatchFilter.update` and :meth:`BatchFilter.step` return, per filter.

    The fields of :class:`UpdateResult` other than the state and covariance (read those
    from :attr:`BatchFilter.x` and :attr:`BatchFilter.P`): ``innovation`` (N, m) with
    angles wrapped, ``S`` (N, m, m), ``nis`` (N,) and ``accepted`` (N,).
    """

    innovation: FloatArray
    S: FloatArray
    nis: FloatArray
    accepted: NDArray[np.bool_]


class BatchFilter:
    """N independent 15-state filters stepped together: the fast path for Monte Carlo runs.

    The same filter as :func:`predict` and :func:`update` (thesis eqs 6.5-6.9, with the
    departures documented there), computed in cache-sized chunks with preallocated
    buffers (see the comment above :data:`BATCH_CHUNK`); results equal those functions'
    up to floating-point rounding (the tests hold them to ``1e-12`` relative).

    Parameters
    ----------
    x:
        States (N, 15), or one state (15,) copied to every filter of ``size``.
    P:
        Covariances (N, 15, 15) or one (15, 15) for every filter, symmetric positive
        semi-definite.
    size:
        N, needed only when both ``x`` and ``P`` are single.
    chunk:
        Filters per chunk (default :data:`BATCH_CHUNK`) of the numpy backend.
    backend:
        The engine. ``"auto"`` (default): the fastest engine this machine has:
        ``"native"`` when a C++ compiler builds it, else
        ``"numba-soa"`` when numba is installed, else ``"numpy"`` (chosen once per
        process; an engine that fails is skipped with a ``RuntimeWarning`` naming why;
        :attr:`backend` says which one runs; speeds in ``docs/performance.md``).
        ``"numpy"``: chunked numpy, below. ``"numba"``: one compiled, fused
        kernel per filter (:mod:`reference.ekf_kernel`; needs the optional ``numba``
        package, imported only here; ``ImportError`` if it is missing), threaded over
        large batches. Same results to rounding. ``"numba-soa"``: the same filter compiled
        as a struct of arrays (each entry of ``x`` and ``P`` stored as an array over the
        filters, looped over innermost, so the compiler vectorizes across filters; same
        results as ``"numba"`` bit for bit); :attr:`x` and :attr:`P` are then transposed
        (non-contiguous) views of (15, N) and (15, 15, N) arrays. ``"native"``: the
        struct-of-arrays filter in C++ (:mod:`reference.ekf_native`, built on first use
        with the machine's C++ compiler; ``ImportError`` without one), the fastest; same
        layout, and the same results as ``"numba"`` bit for bit.

    :attr:`x` and :attr:`P` are read-only views of the current buffers, valid until the
    next :meth:`predict`, :meth:`update` or :meth:`step` (copy them to keep them). A step
    that raises (bad input, pitch at +-pi/2, a singular ``S``) leaves the filters
    unchanged.

    Example: a Monte Carlo step of every filter with a marker pose::

        bank = BatchFilter(x0, P0)
        res = bank.step(dt, Q, z, R, MEASUREMENT_INDICES["marker_pose"], q_convention="rate")
    """

    def __init__(
        self,
        x: ArrayLike,
        P: ArrayLike,
        *,
        size: int | None = None,
        chunk: int = BATCH_CHUNK,
        backend: Literal["auto", "numpy", "numba", "numba-soa", "native"] = "auto",
    ) -> None:
        #: The engine stepping the filters (what ``backend="auto"`` picked).
        self.backend, self._kernel = _compiled_backend(backend)
        self._soa = self.backend in ("numba-soa", "native")
        xs = _as_state(x, "x")
        Ps = _as_covariance(P, "P", STATE_SIZE)
        if xs.ndim > 2 or Ps.ndim > 3:
            raise ShapeError("x", "expected one batch axis: x (N, 15), P (N, 15, 15)")
        sizes = {a.shape[0] for a in (xs, Ps) if a.ndim == (2 if a is xs else 3)}
        if size is not None:
            if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
                raise InvalidArgumentError("size", f"must be a positive integer, got {size!r}")
            sizes.add(int(size))
        if len(sizes) != 1:
            raise ShapeError(
                "P", f"the batch sizes of x, P and size disagree or are missing: {sorted(sizes)}"
            )
        n = sizes.pop()
        if n < 1:
            raise ShapeError("x", "the batch is empty")
        if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
            raise InvalidArgumentError("chunk", f"must be a positive integer, got {chunk!r}")
        self.chunk = as_int(chunk, "chunk", minimum=1, maximum=MAX_SIZE)
        if self._soa:  # struct of arrays: (N, 15) views of (15, N) arrays, and so on
            self._x, self._P = self._kernel.soa_layout(n)
            self._x_next, self._P_next = self._kernel.soa_layout(n)
        else:
            self._x = np.empty((n, STATE_SIZE))
            self._P = np.empty((n, STATE_SIZE, STATE_SIZE))
            self._x_next = np.empty_like(self._x)
            self._P_next = np.empty_like(self._P)
        self._x[:] = xs
        self._x[:, ORIENTATION] = wrap_angle(self._x[:, ORIENTATION])
        self._P[:] = Ps
        if self._kernel is not None:  # its prediction computes one triangle of F P F^T
            self._P[:] = _symmetrize(self._P)
        c = min(self.chunk, n)
        self._P_work = np.empty((c, STATE_SIZE, STATE_SIZE))
        self._F = np.empty((c, STATE_SIZE, STATE_SIZE))
        self._FT = np.empty((c, STATE_SIZE, STATE_SIZE))
        self._F_dt: float | None = None  # the dt whose constant Jacobian F holds

    @property
    def size(self) -> int:
        """The number of filters N."""
        return int(self._x.shape[0])

    @property
    def x(self) -> FloatArray:
        """The states (N, 15), a read-only view valid until the next step."""
        view = self._x.view()
        view.flags.writeable = False
        return view

    @property
    def P(self) -> FloatArray:
        """The covariances (N, 15, 15), a read-only view valid until the next step."""
        view = self._P.view()
        view.flags.writeable = False
        return view

    def _chunks(self) -> Iterable[slice]:
        n = self.size
        return (slice(i, min(i + self.chunk, n)) for i in range(0, n, self.chunk))

    def _jacobian_buffers(self, dt: float, c: int) -> tuple[FloatArray, FloatArray]:
        if self._F_dt != dt:
            F0 = _constant_jacobian(dt)
            self._F[:] = F0
            self._FT[:] = F0.T
            self._F_dt = dt
        return self._F[:c], self._FT[:c]

    def _process_noise(
        self, dt: ArrayLike, Q: ArrayLike, q_convention: QConvention, validate: bool
    ) -> tuple[float, FloatArray, float | None]:
        """``(dt, Q, q_scale)`` with ``Q_k = q_scale * Q`` (``None``: ``Q_k = Q``)."""
        if q_convention not in ("per_step", "rate"):
            raise InvalidArgumentError(
                "q_convention", f"must be 'per_step' or 'rate', got {q_convention!r}"
            )
        if validate:
            step = _as_dt(dt)
            Qa = _as_covariance(Q, "Q", STATE_SIZE, (self.size,))
            if Qa.ndim > 3:
                raise ShapeError("Q", f"expected (15, 15) or (N, 15, 15), got {Qa.shape}")
        else:
            step, Qa = float(dt), np.asarray(Q, dtype=np.float64)  # type: ignore[arg-type]
        return step, Qa, (None if q_convention == "per_step" else step)

    def _measurement(
        self,
        z: ArrayLike,
        R: ArrayLike,
        indices: Sequence[int],
        gate: float | None,
        validate: bool,
    ) -> tuple[FloatArray, FloatArray, tuple[int, ...], float | None]:
        if not validate:
            return (
                np.asarray(z, dtype=np.float64),
                np.asarray(R, dtype=np.float64),
                tuple(int(i) for i in indices),
                gate,
            )
        idx = _as_indices(indices)
        m = len(idx)
        za = as_array(z, "z", (..., m))
        if za.shape[:-1] not in ((), (self.size,)):
            raise ShapeError("z", f"expected ({m},) or ({self.size}, {m}), got {za.shape}")
        Ra = _as_covariance(R, "R", m, (self.size,))
        if Ra.ndim > 3:
            raise ShapeError("R", f"expected ({m}, {m}) or ({self.size}, {m}, {m})")
        g = None if gate is None else as_positive(gate, "gate")
        return za, Ra, idx, g

    def _run(
        self,
        dt: float | None,
        Q: FloatArray | None,
        q_scale: float | None,
        meas: tuple[FloatArray, FloatArray, tuple[int, ...], float | None] | None,
    ) -> BatchUpdate | None:
        """Predict (when ``dt`` is given) and/or update every chunk into the spare buffers,
        then swap them in; nothing changes if a chunk raises."""
        out: BatchUpdate | None = None
        if self._kernel is not None:  # compiled backend: every filter in one call
            scale = 1.0 if q_scale is None else q_scale
            engine = self._kernel.run_soa if self._soa else self._kernel.run
            out = engine(self._x, self._P, self._x_next, self._P_next, dt, Q, scale, meas)
            self._x, self._x_next = self._x_next, self._x
            self._P, self._P_next = self._P_next, self._P
            return out
        Q_k = Q if q_scale is None or Q is None else q_scale * Q
        if meas is not None:
            m = len(meas[2])
            out = BatchUpdate(
                np.empty((self.size, m)),
                np.empty((self.size, m, m)),
                np.empty(self.size),
                np.empty(self.size, dtype=bool),
            )
        for sl in self._chunks():
            c = sl.stop - sl.start
            x, P = self._x[sl], self._P[sl]
            if dt is not None:
                assert Q_k is not None
                F, FT = self._jacobian_buffers(dt, c)
                Q_c = Q_k if Q_k.ndim == 2 else Q_k[sl]
                P_pred = self._P_next[sl] if meas is None else self._P_work[:c]
                # the fused step symmetrizes once, after its update
                x = _predict_chunk(x, P, dt, Q_c, F, FT, P_pred, symmetrize=meas is None)
                P = P_pred
            if meas is None:
                self._x_next[sl] = x
                continue
            assert out is not None
            z, R, idx, gate = meas
            z_c = z if z.ndim == 1 else z[sl]
            R_c = R if R.ndim == 2 else R[sl]
            x_new, nu, S, nis, acc = _update_chunk(x, P, z_c, R_c, idx, gate, self._P_next[sl])
            self._x_next[sl] = x_new
            out.innovation[sl], out.S[sl], out.nis[sl], out.accepted[sl] = nu, S, nis, acc
        self._x, self._x_next = self._x_next, self._x
        self._P, self._P_next = self._P_next, self._P
        return out

    def predict(
        self, dt: float, Q: ArrayLike, *, q_convention: QConvention, validate: bool = True
    ) -> None:
        """:func:`predict` every filter by ``dt`` (same arguments; ``Q`` (15, 15) shared or
        (N, 15, 15))."""
        validate = as_bool(validate, "validate")
        step, Qa, q_scale = self._process_noise(dt, Q, q_convention, validate)
        self._run(step, Qa, q_scale, None)

    def update(
        self,
        z: ArrayLike,
        R: ArrayLike,
        indices: Sequence[int],
        *,
        gate: float | None = None,
        validate: bool = True,
    ) -> BatchUpdate:
        """:func:`update` every filter (``z`` (N, m) or (m,) shared, ``R`` (m, m) or
        (N, m, m)); rejected filters (gate) keep their state."""
        validate = as_bool(validate, "validate")
        res = self._run(None, None, None, self._measurement(z, R, indices, gate, validate))
        assert res is not None
        if validate and not (np.isfinite(res.nis).all() and np.isfinite(self._x).all()):
            # Finite but extreme z or R (1e300) overflowed the update.
            raise NonFiniteError("z", "value too large: the update is not finite in float64")
        return res

    def step(
        self,
        dt: float,
        Q: ArrayLike,
        z: ArrayLike,
        R: ArrayLike,
        indices: Sequence[int],
        *,
        q_convention: QConvention,
        gate: float | None = None,
        validate: bool = True,
    ) -> BatchUpdate:
        """:meth:`predict` then :meth:`update`, fused chunk by chunk (one pass over memory)."""
        validate = as_bool(validate, "validate")
        step, Qa, q_scale = self._process_noise(dt, Q, q_convention, validate)
        res = self._run(step, Qa, q_scale, self._measurement(z, R, indices, gate, validate))
        assert res is not None
        return res
