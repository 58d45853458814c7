"""Rotations, quaternions, rigid transforms and the marker-to-vehicle chain.

Giacomazzo, Padova 2020, section 4.1.3 (FFV pose with respect to the world,
eqs 4.4-4.10), Listing B.1 (``marker_localization``: quaternion conversions
and the chapter-8 gates) and Tables 7.4 (camera mounts), A.5-A.6 (markers).

Conventions
-----------
- ``R_a_b, t_a_b`` maps coordinates in frame a to frame b:
  ``p_b = R_a_b p_a + t_a_b``; so ``t_a_b`` is the origin of a expressed in b
  and ``R_a_b``'s columns are a's axes expressed in b. The thesis writes the
  same pair as ``R_a^b, T_a^b``.
- Quaternions are ``(x, y, z, w)`` (ROS, scipy), unit norm; outputs have the
  canonical sign ``w >= 0`` (see :func:`matrix_to_quaternion`).
- Roll, pitch, yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (ROS / tf ``sxyz``,
  scipy ``Rotation.from_euler('xyz', [roll, pitch, yaw])``, extrinsic).
- SI units, REP-103 frames (vehicle x forward, y left, z up; camera optical
  frames z forward, x right, y down).

Everything is batched over leading dimensions: rotations ``(..., 3, 3)``,
vectors ``(..., 3)``, quaternions ``(..., 4)``, with numpy broadcasting
between arguments. Bad input raises a typed error from
:mod:`agvloc.reference.errors` naming the argument.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import (
    ROTATION_TOLERANCE,
    as_array,
    as_int,
    as_positive,
    as_rotation,
)

__all__ = [
    "QUATERNION_NORM_MINIMUM",
    "FrameGraph",
    "GateRejection",
    "MarkerObservation",
    "Transform",
    "VehiclePoseEstimate",
    "apply",
    "camera_planar_angle",
    "compose",
    "estimate_vehicle_pose",
    "from_matrix",
    "invert",
    "listing_b1_quaternion_matrix",
    "matrix_to_quaternion",
    "matrix_to_rpy",
    "quaternion_to_matrix",
    "quaternion_to_rpy",
    "rig_frame_graph",
    "rpy_to_matrix",
    "rpy_to_quaternion",
    "to_matrix",
    "validate_rotation",
    "vehicle_in_camera",
    "vehicle_in_marker",
    "vehicle_in_world",
    "vehicle_pose_from_marker",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]

#: Quaternions with a norm below this cannot be normalized and are rejected.
QUATERNION_NORM_MINIMUM = 1e-12

#: Below this value of ``cos(pitch)`` (tf's ``4 eps``) matrix_to_rpy treats the
#: rotation as gimbal-locked.
_GIMBAL_EPS = 4.0 * np.finfo(np.float64).eps


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------


def _check_mapping(value: object, name: str) -> None:
    """``value`` must be a mapping (name or id -> pose pair)."""
    if not isinstance(value, Mapping):
        raise InvalidArgumentError(name, f"expected a mapping, got {type(value).__name__}")


def validate_rotation(R: ArrayLike, name: str = "rotation") -> FloatArray:
    """Return ``R`` as a float64 ``(..., 3, 3)`` array of proper rotations.

    Section 4.1.3 assumes proper rotations; the check is not printed.

    The criterion is :func:`agvloc.reference.validation.as_rotation`'s:
    ``max |R^T R - I| <= ROTATION_TOLERANCE`` and ``|det R - 1| <=
    ROTATION_TOLERANCE``. A fast batched check (one matmul and the triple
    product) accepts the valid batches; anything it does not accept goes to
    ``as_rotation``, which raises the typed error naming ``name``.

    Raises
    ------
    ShapeError, NonFiniteError, NotARotationError
    """
    # Real numbers only (a complex or object array must not slip through the fast path).
    r = as_array(R, name, finite=False)
    if r.ndim >= 2 and r.shape[-2:] == (3, 3) and np.all(np.isfinite(r)):
        if r.size == 0:
            return r
        if _orthonormality_error(r) <= ROTATION_TOLERANCE and (
            np.max(np.abs(_det3(r) - 1.0)) <= ROTATION_TOLERANCE
        ):
            return r
    # as_rotation raises the typed error; huge entries must not also warn from det.
    with np.errstate(over="ignore", invalid="ignore"):
        return as_rotation(R, name)


def _orthonormality_error(r: FloatArray) -> float:
    """``max |R^T R - I|`` over a batch, from the six column dot products.

    The same quantity as :func:`agvloc.reference.validation.as_rotation` checks,
    computed without a strided batched matmul (about 4x faster).
    """
    flat = r.reshape(-1, 3, 3)
    cols = [flat[:, :, k] for k in range(3)]

    def dot(i: int, j: int) -> FloatArray:
        return np.einsum("ij,ij->i", cols[i], cols[j])

    worst = 0.0
    for i in range(3):
        worst = max(worst, float(np.max(np.abs(dot(i, i) - 1.0))))
        for j in range(i + 1, 3):
            worst = max(worst, float(np.max(np.abs(dot(i, j)))))
    return worst


def _det3(r: FloatArray) -> FloatArray:
    """Determinants of (..., 3, 3) matrices by the triple product (fast, exact enough)."""
    a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
    return (
        a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
        - a[..., 1] * (b[..., 0] * c[..., 2] - b[..., 2] * c[..., 0])
        + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0])
    )


def _vectors(value: ArrayLike, name: str) -> FloatArray:
    return as_array(value, name, (..., 3))


def _check_output(result: FloatArray, name: str) -> FloatArray:
    if not np.all(np.isfinite(result)):
        raise InvalidArgumentError(name, "values so large that the result overflows float64")
    return result


def _broadcast_error(exc: ValueError, names: str) -> ShapeError:
    return ShapeError(names, f"batch shapes do not broadcast ({exc})")


def _matvec(R: FloatArray, v: FloatArray) -> FloatArray:
    """``R v`` over broadcast batch dimensions."""
    return np.einsum("...ij,...j->...i", R, v)


# ---------------------------------------------------------------------------
# Quaternions (Listing B.1, corrected)
# ---------------------------------------------------------------------------


def quaternion_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices of quaternions ``(..., 4)`` in ``(x, y, z, w)`` order.

    The quaternion is normalized first, so any non-zero multiple of a unit
    quaternion gives the same rotation (and ``q`` and ``-q`` too)::

        [[1 - 2(y^2 + z^2), 2(xy - zw),       2(xz + yw)      ],
         [2(xy + zw),       1 - 2(x^2 + z^2), 2(yz - xw)      ],
         [2(xz - yw),       2(yz + xw),       1 - 2(x^2 + y^2)]]

    Departure from Listing B.1 (``quaternion_matrix_function``): its element
    [2, 1] is ``2(yz - xw)``; the correct value is ``2(yz + xw)``. The
    listing's matrix is not orthogonal whenever ``x w != 0`` (see
    :func:`listing_b1_quaternion_matrix`).

    Raises
    ------
    ShapeError, NonFiniteError
    InvalidArgumentError
        Naming ``q``, when a norm is below :data:`QUATERNION_NORM_MINIMUM`.
    """
    quat = as_array(q, "q", (..., 4))
    with np.errstate(over="ignore", invalid="ignore"):
        norm2 = np.einsum("...i,...i->...", quat, quat)
    if not np.all(np.isfinite(norm2)):
        raise InvalidArgumentError("q", "values so large that the norm overflows float64")
    if np.any(norm2 < QUATERNION_NORM_MINIMUM**2):
        raise InvalidArgumentError(
            "q", f"zero quaternion (norm < {QUATERNION_NORM_MINIMUM:g}) is not a rotation"
        )
    # s = 2 / |q|^2 folds the normalization into the products.
    s = 2.0 / norm2
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    out = np.empty((*quat.shape[:-1], 3, 3))
    out[..., 0, 0] = 1.0 - (yy + zz)
    out[..., 0, 1] = xy - wz
    out[..., 0, 2] = xz + wy
    out[..., 1, 0] = xy + wz
    out[..., 1, 1] = 1.0 - (xx + zz)
    out[..., 1, 2] = yz - wx
    out[..., 2, 0] = xz - wy
    out[..., 2, 1] = yz + wx
    out[..., 2, 2] = 1.0 - (xx + yy)
    return out


def listing_b1_quaternion_matrix(q: ArrayLike) -> FloatArray:
    """Listing B.1's ``quaternion_matrix_function``, bug included -- for tests only.

    Reproduced to document the erratum: element [2, 1] is ``2(yz - xw)``
    where the correct matrix has ``2(yz + xw)``. It does not normalize. Do not
    use it for anything but showing that its output is not a rotation.
    """
    quat = as_array(q, "q", (4,))
    if np.any(np.abs(quat) > 1e100):
        raise InvalidArgumentError("q", "values so large that the products overflow float64")
    x, y, z, w = (float(v) for v in quat)
    return np.array(
        [
            [1 - 2 * y**2 - 2 * z**2, 2 * x * y - 2 * z * w, 2 * x * z + 2 * y * w],
            [2 * x * y + 2 * z * w, 1 - 2 * x**2 - 2 * z**2, 2 * y * z - 2 * x * w],
            [2 * x * z - 2 * y * w, 2 * y * z - 2 * x * w, 1 - 2 * x**2 - 2 * y**2],
        ]
    )


def _canonical(quat: FloatArray) -> FloatArray:
    """Flip ``q`` to ``-q`` where needed so that w > 0, or w == 0 and the
    first non-zero of x, y, z is positive (in place)."""
    w = quat[..., 3]
    x, y, z = quat[..., 0], quat[..., 1], quat[..., 2]
    lead = np.where(x != 0, x, np.where(y != 0, y, z))
    flip = (w < 0) | ((w == 0) & (lead < 0))
    quat[flip] *= -1.0
    return quat


def matrix_to_quaternion(R: ArrayLike) -> FloatArray:
    """Unit quaternions ``(..., 4)`` in ``(x, y, z, w)`` of rotation matrices.

    Shepperd's method: of ``4w^2 = 1 + tr R``, ``4x^2 = 1 + 2 R00 - tr R``,
    ``4y^2 = 1 + 2 R11 - tr R``, ``4z^2 = 1 + 2 R22 - tr R`` take the
    largest, its square root, and the other three components from the
    off-diagonal sums/differences divided by it. The divisor is at least 1/2,
    so the conversion is accurate for every rotation, 180 degrees included.

    Departure from Listing B.1 (``quaternion_from_matrix``): the listing
    always takes ``w = sqrt(1 + tr R)/2`` and divides by ``4w``, which is a
    division by zero (or a NaN from a negative square root) at 180 degrees and
    loses all accuracy near it.

    Canonical sign: ``q`` and ``-q`` are the same rotation; the result has
    ``w >= 0``, and when ``w == 0`` exactly (a half turn), the first non-zero
    of ``x, y, z`` is positive (scipy's ``as_quat(canonical=True)`` rule). Near
    a half turn the rule is discontinuous, as any sign rule must be.

    Raises
    ------
    ShapeError, NonFiniteError, NotARotationError
        Naming ``R``.
    """
    r = validate_rotation(R, "R")
    r00, r11, r22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    trace = r00 + r11 + r22
    # 4 q_k^2 for q = (x, y, z, w); pick the largest.
    squares = (
        1.0 + 2.0 * r00 - trace,
        1.0 + 2.0 * r11 - trace,
        1.0 + 2.0 * r22 - trace,
        1.0 + trace,
    )
    pick = np.argmax(np.stack(squares, axis=-1), axis=-1)
    four_qk_sq = np.choose(pick, squares)  # 4 q_k^2 >= 1 for the largest
    d21 = r[..., 2, 1] - r[..., 1, 2]  # 4 w x
    d02 = r[..., 0, 2] - r[..., 2, 0]  # 4 w y
    d10 = r[..., 1, 0] - r[..., 0, 1]  # 4 w z
    s10 = r[..., 1, 0] + r[..., 0, 1]  # 4 x y
    s02 = r[..., 0, 2] + r[..., 2, 0]  # 4 x z
    s21 = r[..., 2, 1] + r[..., 1, 2]  # 4 y z
    # For the chosen k every component j is (4 q_k q_j) / (4 q_k), with q_k > 0.
    inv_four_qk = 0.5 / np.sqrt(four_qk_sq)
    quat = np.empty((*r.shape[:-2], 4))
    quat[..., 0] = np.choose(pick, (four_qk_sq, s10, s02, d21)) * inv_four_qk
    quat[..., 1] = np.choose(pick, (s10, four_qk_sq, s21, d02)) * inv_four_qk
    quat[..., 2] = np.choose(pick, (s02, s21, four_qk_sq, d10)) * inv_four_qk
    quat[..., 3] = np.choose(pick, (d21, d02, d10, four_qk_sq)) * inv_four_qk
    # Renormalize away the rounding (and the tolerance of near-rotations).
    quat /= np.sqrt(np.einsum("...i,...i->...", quat, quat))[..., None]
    return _canonical(quat)


# ---------------------------------------------------------------------------
# Roll, pitch, yaw
# ---------------------------------------------------------------------------


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Angles wrapped to (-pi, pi], elementwise; any shape (0-d for a scalar).

    Not printed in the thesis: its innovations must be wrapped (errata, ch. 6).

    ``-pi`` maps to ``pi``. Raises NonFiniteError naming ``a`` for NaN/inf.
    """
    ang = as_array(a, "a")
    if ang.size <= _FEW_ANGLES:  # a filter's three angles: floats beat numpy's per-call cost
        return np.array([_wrap_one(v) for v in ang.ravel().tolist()]).reshape(ang.shape)
    # Angles already in range are returned untouched (bit for bit): the shift
    # below would round small angles away.
    inside = (ang > -math.pi) & (ang <= math.pi)
    if inside.all():  # the common case (a filter's angles stay wrapped): nothing to shift
        return ang.copy()
    wrapped = math.pi - np.mod(math.pi - ang, 2.0 * math.pi)
    # mod can round up to exactly 2 pi for tiny negative arguments.
    wrapped = np.where(wrapped <= -math.pi, wrapped + 2.0 * math.pi, wrapped)
    return np.where(inside, ang, wrapped)


#: Up to this many angles are wrapped one by one in float arithmetic (the same operations:
#: Python's float % and numpy's mod are both the floored fmod, so the results are equal).
_FEW_ANGLES = 8


def _wrap_one(a: float) -> float:
    """One angle of :func:`wrap_angle`, in float arithmetic."""
    if -math.pi < a <= math.pi:
        return a
    wrapped = math.pi - (math.pi - a) % (2.0 * math.pi)
    return wrapped + 2.0 * math.pi if wrapped <= -math.pi else wrapped


def rpy_to_matrix(rpy: ArrayLike) -> FloatArray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` for ``rpy = (roll, pitch, yaw)`` (..., 3).

    Fixed-axis (extrinsic) x-y-z rotations, as ROS / tf (``sxyz``) and scipy
    ``Rotation.from_euler('xyz', rpy)``; angles in radians (any finite value).
    """
    angles = _vectors(rpy, "rpy")
    cr, sr = np.cos(angles[..., 0]), np.sin(angles[..., 0])
    cp, sp = np.cos(angles[..., 1]), np.sin(angles[..., 1])
    cy, sy = np.cos(angles[..., 2]), np.sin(angles[..., 2])
    out = np.empty((*angles.shape[:-1], 3, 3))
    for i, row in enumerate(rpy_matrix_entries(cr, sr, cp, sp, cy, sy)):
        for j, entry in enumerate(row):
            out[..., i, j] = entry
    return out


def rpy_matrix_entries(cr: Any, sr: Any, cp: Any, sp: Any, cy: Any, sy: Any) -> Any:
    """The rows of :func:`rpy_to_matrix` from the cosines and sines of roll, pitch, yaw.

    ``Rz(yaw) Ry(pitch) Rx(roll)`` multiplied out, entry by entry; each argument a number
    or an array (the EKF's model evaluates it on one filter's floats, or on arrays over
    filters, :mod:`agvloc.reference.ekf.model`). Returns a 3-tuple of 3-tuples.
    """
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def matrix_to_rpy(R: ArrayLike) -> FloatArray:
    """Roll, pitch, yaw ``(..., 3)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Ranges: roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2].
    ``pitch = atan2(-R20, hypot(R00, R10))``, ``roll = atan2(R21, R22)``,
    ``yaw = atan2(R10, R00)``.

    Gimbal lock (``cos(pitch) = hypot(R00, R10) <= 4 eps``, pitch = +-pi/2):
    only ``roll - yaw`` (pitch up) or ``roll + yaw`` (pitch down) is defined;
    the choice made is tf's ``euler_from_matrix``: ``yaw = 0`` and
    ``roll = atan2(-R12, R11)``, which reproduces R exactly.
    """
    r = validate_rotation(R, "R")
    cos_pitch = np.hypot(r[..., 0, 0], r[..., 1, 0])
    locked = cos_pitch <= _GIMBAL_EPS
    out = np.empty((*r.shape[:-2], 3))
    out[..., 1] = np.arctan2(-r[..., 2, 0], cos_pitch)
    out[..., 0] = np.where(
        locked, np.arctan2(-r[..., 1, 2], r[..., 1, 1]), np.arctan2(r[..., 2, 1], r[..., 2, 2])
    )
    out[..., 2] = np.where(locked, 0.0, np.arctan2(r[..., 1, 0], r[..., 0, 0]))
    # atan2 returns -pi for (-0, negative); the documented range is (-pi, pi].
    out[..., 0] = np.where(out[..., 0] <= -math.pi, math.pi, out[..., 0])
    out[..., 2] = np.where(out[..., 2] <= -math.pi, math.pi, out[..., 2])
    return out


def quaternion_to_rpy(q: ArrayLike) -> FloatArray:
    """Roll, pitch, yaw of ``(x, y, z, w)`` quaternions (see :func:`matrix_to_rpy`).

    Listing B.1 (euler_from_quaternion), ROS convention.
    """
    return matrix_to_rpy(quaternion_to_matrix(q))


def rpy_to_quaternion(rpy: ArrayLike) -> FloatArray:
    """Canonical ``(x, y, z, w)`` quaternions of ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Listing B.1, ROS convention.

    ``q = q_z(yaw) q_y(pitch) q_x(roll)`` from the half angles, then the
    canonical sign of :func:`matrix_to_quaternion` (``w >= 0``).
    """
    angles = _vectors(rpy, "rpy")
    half = 0.5 * angles
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    quat = np.empty((*angles.shape[:-1], 4))
    quat[..., 0] = sr * cp * cy - cr * sp * sy
    quat[..., 1] = cr * sp * cy + sr * cp * sy
    quat[..., 2] = cr * cp * sy - sr * sp * cy
    quat[..., 3] = cr * cp * cy + sr * sp * sy
    return _canonical(quat)


# ---------------------------------------------------------------------------
# Rigid transforms
# ---------------------------------------------------------------------------


def compose(
    R_b_c: ArrayLike, t_b_c: ArrayLike, R_a_b: ArrayLike, t_a_b: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Chain two transforms, *outer first*: (b -> c) after (a -> b) is a -> c.

    Section 4.1.3 (the products of eqs 4.8-4.10).

    ``p_c = R_b_c (R_a_b p_a + t_a_b) + t_b_c``, so
    ``R_a_c = R_b_c R_a_b`` and ``t_a_c = R_b_c t_a_b + t_b_c`` -- the same
    order as the 4x4 product ``M_a_c = M_b_c M_a_b``. Batch dimensions
    broadcast.
    """
    rbc = validate_rotation(R_b_c, "R_b_c")
    tbc = _vectors(t_b_c, "t_b_c")
    rab = validate_rotation(R_a_b, "R_a_b")
    tab = _vectors(t_a_b, "t_a_b")
    try:
        r_ac = np.matmul(rbc, rab)
        with np.errstate(over="ignore", invalid="ignore"):
            t_ac = _matvec(rbc, tab) + tbc
    except ValueError as exc:
        raise _broadcast_error(exc, "R_a_b") from None
    return r_ac, _check_output(t_ac, "t_a_b")


def invert(R_a_b: ArrayLike, t_a_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Inverse transform: ``R_b_a = R_a_b^T``, ``t_b_a = -R_a_b^T t_a_b``.

    Eqs 4.4-4.5, with the minus sign the print lacks (errata).
    """
    r = validate_rotation(R_a_b, "R_a_b")
    t = _vectors(t_a_b, "t_a_b")
    r_ba = np.ascontiguousarray(np.swapaxes(r, -1, -2))
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            t_ba = -_matvec(r_ba, t)
    except ValueError as exc:
        raise _broadcast_error(exc, "t_a_b") from None
    return r_ba, _check_output(t_ba, "t_a_b")


def apply(R_a_b: ArrayLike, t_a_b: ArrayLike, points_a: ArrayLike) -> FloatArray:
    """Points in frame b: ``p_b = R_a_b p_a + t_a_b`` for ``points_a`` (..., 3).

    Eq 3.8 (x = R X + T) and eq 4.9.

    A single transform applied to (N, 3) points uses one BLAS product.
    """
    r = validate_rotation(R_a_b, "R_a_b")
    t = _vectors(t_a_b, "t_a_b")
    p = _vectors(points_a, "points_a")
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            out = p @ r.T + t if r.ndim == 2 else _matvec(r, p) + t
    except ValueError as exc:
        raise _broadcast_error(exc, "points_a") from None
    return _check_output(out, "points_a")


def to_matrix(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Homogeneous ``(..., 4, 4)`` matrices ``[[R, t], [0, 0, 0, 1]]``.

    The 4x4 G of eq 3.7.
    """
    r = validate_rotation(R, "R")
    v = _vectors(t, "t")
    try:
        batch = np.broadcast_shapes(r.shape[:-2], v.shape[:-1])
    except ValueError as exc:
        raise _broadcast_error(exc, "t") from None
    out = np.zeros((*batch, 4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = v
    out[..., 3, 3] = 1.0
    return out


def from_matrix(M: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(R, t)`` of homogeneous ``(..., 4, 4)`` matrices.

    The 4x4 G of eq 3.7, inverted.

    Raises InvalidArgumentError naming ``M`` if the bottom row is not
    ``[0, 0, 0, 1]`` (within :data:`~agvloc.reference.validation.ROTATION_TOLERANCE`)
    and NotARotationError if the upper-left block is not a rotation.
    """
    m = as_array(M, "M", (..., 4, 4))
    bottom = m[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])
    if bottom.size and np.max(np.abs(bottom)) > ROTATION_TOLERANCE:
        raise InvalidArgumentError("M", "bottom row is not [0, 0, 0, 1]: not a rigid transform")
    r = validate_rotation(m[..., :3, :3], "M")
    return np.ascontiguousarray(r), np.ascontiguousarray(m[..., :3, 3])


def _readonly(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Transform:
    """An immutable rigid transform (or batch of them), ``p_b = R p_a + t``.

    ``Transform(rotation, translation)`` with rotation ``(..., 3, 3)`` and
    translation ``(..., 3)`` (validated, stored as read-only copies). ``T_b_c @
    T_a_b`` is ``T_a_c`` (outer first, as 4x4 matrices multiply).

    >>> T = Transform.from_quaternion([0, 0, 0.7071067811865476, 0.7071067811865476], [1, 0, 0])
    >>> T.apply([1.0, 0.0, 0.0]).round(12).tolist()
    [1.0, 1.0, 0.0]
    """

    rotation: FloatArray
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = validate_rotation(self.rotation, "rotation")
        t = _vectors(self.translation, "translation")
        try:
            np.broadcast_shapes(r.shape[:-2], t.shape[:-1])
        except ValueError as exc:
            raise _broadcast_error(exc, "translation") from None
        object.__setattr__(self, "rotation", _readonly(r))
        object.__setattr__(self, "translation", _readonly(t))

    @classmethod
    def identity(cls) -> Transform:
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quaternion(cls, q: ArrayLike, t: ArrayLike) -> Transform:
        """From an ``(x, y, z, w)`` quaternion (normalized) and a translation."""
        return cls(quaternion_to_matrix(q), _vectors(t, "t"))

    @classmethod
    def from_rpy(cls, rpy: ArrayLike, t: ArrayLike) -> Transform:
        """From roll, pitch, yaw (``Rz Ry Rx``) and a translation."""
        return cls(rpy_to_matrix(rpy), _vectors(t, "t"))

    @classmethod
    def from_matrix(cls, M: ArrayLike) -> Transform:
        """From a homogeneous ``(..., 4, 4)`` matrix."""
        return cls(*from_matrix(M))

    def as_matrix(self) -> FloatArray:
        """The homogeneous ``(..., 4, 4)`` matrix."""
        return to_matrix(self.rotation, self.translation)

    def as_quaternion(self) -> FloatArray:
        """The canonical ``(x, y, z, w)`` quaternion of the rotation."""
        return matrix_to_quaternion(self.rotation)

    def as_rpy(self) -> FloatArray:
        """Roll, pitch, yaw of the rotation."""
        return matrix_to_rpy(self.rotation)

    def inv(self) -> Transform:
        """The inverse transform (b -> a)."""
        return Transform(*invert(self.rotation, self.translation))

    def apply(self, points: ArrayLike) -> FloatArray:
        """``R p + t`` for points ``(..., 3)``."""
        return apply(self.rotation, self.translation, points)

    def __matmul__(self, other: Transform) -> Transform:
        if not isinstance(other, Transform):
            return NotImplemented
        return Transform(
            *compose(self.rotation, self.translation, other.rotation, other.translation)
        )

    def __repr__(self) -> str:
        return (
            f"Transform(rotation={self.rotation.tolist()}, translation={self.translation.tolist()})"
        )


# ---------------------------------------------------------------------------
# The thesis chain, section 4.1.3 (corrected)
# ---------------------------------------------------------------------------


def vehicle_in_camera(R_c_v: ArrayLike, t_c_v: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Vehicle pose in the camera frame from the camera mount, eqs 4.4-4.5.

    ``R_v_c = (R_c_v)^T`` (eq 4.5) and ``t_v_c = -(R_c_v)^T t_c_v``.

    Departure from the print: eq 4.4 reads ``T_v^c = (R_c^v)^T T_c^v`` without
    the minus sign (errata); Listing B.1 gets it right by inverting a 4x4
    matrix.
    """
    r = validate_rotation(R_c_v, "R_c_v")
    t = _vectors(t_c_v, "t_c_v")
    return invert(r, t)


def vehicle_in_marker(
    R_t_c: ArrayLike, t_t_c: ArrayLike, R_v_c: ArrayLike, t_v_c: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Vehicle pose in the marker (tag) frame, eqs 4.6-4.8.

    ``(R_t_c, t_t_c)`` is the marker pose in the camera frame (what a detector
    returns), ``(R_v_c, t_v_c)`` the vehicle pose in the camera frame
    (:func:`vehicle_in_camera`). Then ``R_v_t = R_t_c^T R_v_c`` and
    ``t_v_t = R_t_c^T (t_v_c - t_t_c)``.

    Departures from the print (errata): eqs 4.6-4.7 add ``T_t^c + T_v^c``
    where the difference ``T_v^c - T_t^c`` is needed (with eq 4.4's missing
    minus the printed chain negates the result); eq 4.8 multiplies in the
    wrong order, ``(R_c^v)^T (R_t^c)^T`` instead of ``(R_t^c)^T (R_c^v)^T``.
    """
    r_tc = validate_rotation(R_t_c, "R_t_c")
    t_tc = _vectors(t_t_c, "t_t_c")
    r_vc = validate_rotation(R_v_c, "R_v_c")
    t_vc = _vectors(t_v_c, "t_v_c")
    r_ct, t_ct = invert(r_tc, t_tc)  # camera in marker: R_t_c^T, -R_t_c^T t_t_c
    return compose(r_ct, t_ct, r_vc, t_vc)


def vehicle_in_world(
    R_t_w: ArrayLike, t_t_w: ArrayLike, R_v_t: ArrayLike, t_v_t: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Vehicle pose in the world frame from the marker's surveyed pose, eqs 4.9-4.10.

    ``t_v_w = t_t_w + R_t_w t_v_t`` (eq 4.9), ``R_v_w = R_t_w R_v_t``.

    Departure from the print: eq 4.10 reads ``R_t^w R_t^t R_v^t``; ``R_t^t``
    is a typo (the identity at best) and is dropped (errata).
    """
    r_tw = validate_rotation(R_t_w, "R_t_w")
    t_tw = _vectors(t_t_w, "t_t_w")
    r_vt = validate_rotation(R_v_t, "R_v_t")
    t_vt = _vectors(t_v_t, "t_v_t")
    return compose(r_tw, t_tw, r_vt, t_vt)


def vehicle_pose_from_marker(
    R_t_c: ArrayLike,
    t_t_c: ArrayLike,
    R_c_v: ArrayLike,
    t_c_v: ArrayLike,
    R_t_w: ArrayLike,
    t_t_w: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """The vehicle pose in the world from one marker detection, eqs 4.4-4.10.

    Chains :func:`vehicle_in_camera`, :func:`vehicle_in_marker` and
    :func:`vehicle_in_world`; equivalently
    ``M_v_w = M_t_w M_t_c^-1 M_c_v^-1`` with 4x4 matrices.
    """
    r_vc, t_vc = vehicle_in_camera(R_c_v, t_c_v)
    r_vt, t_vt = vehicle_in_marker(R_t_c, t_t_c, r_vc, t_vc)
    return vehicle_in_world(R_t_w, t_t_w, r_vt, t_vt)


# ---------------------------------------------------------------------------
# Chapter-8 gates (Listing B.1, line 61)
# ---------------------------------------------------------------------------


def _pose_pair(value: Any, name: str) -> tuple[FloatArray, FloatArray]:
    """Validate a ``(R, t)`` pair from a mapping, keeping the mapping's name."""
    try:
        r_value, t_value = value
    except (TypeError, ValueError):
        raise InvalidArgumentError(name, "must be a pair (R, t)") from None
    r = validate_rotation(r_value, name)
    t = as_array(t_value, name, (3,))
    if r.shape != (3, 3):
        raise ShapeError(name, f"expected a (3, 3) rotation, got {r.shape}")
    return r, t


@dataclass(frozen=True, eq=False)
class MarkerObservation:
    """One marker detection: the marker pose in a camera's optical frame.

    ``R_t_c, t_t_c`` map marker coordinates to camera coordinates (the pose an
    ALVAR / ArUco detector returns; the thesis's ``R_{t_i}^c, T_{t_i}^c``).
    """

    marker_id: int
    camera: str
    R_t_c: FloatArray
    t_t_c: FloatArray

    def __post_init__(self) -> None:
        if isinstance(self.marker_id, bool) or not isinstance(self.marker_id, int | np.integer):
            raise InvalidArgumentError("marker_id", f"must be an int, got {self.marker_id!r}")
        if not isinstance(self.camera, str):
            raise InvalidArgumentError("camera", f"must be a str, got {self.camera!r}")
        r = validate_rotation(self.R_t_c, "R_t_c")
        if r.shape != (3, 3):
            raise ShapeError("R_t_c", f"expected shape (3, 3), got {r.shape}")
        # ids are non-negative and fit in int64 (every dictionary has far fewer)
        object.__setattr__(
            self, "marker_id", as_int(self.marker_id, "marker_id", minimum=0, maximum=2**63 - 1)
        )
        object.__setattr__(self, "R_t_c", _readonly(r))
        object.__setattr__(self, "t_t_c", _readonly(as_array(self.t_t_c, "t_t_c", (3,))))


@dataclass(frozen=True, eq=False)
class VehiclePoseEstimate:
    """A vehicle pose in the world from one accepted observation, with its gate values."""

    R_v_w: FloatArray
    t_v_w: FloatArray
    marker_id: int
    camera: str
    planar_angle: float
    distance: float


@dataclass(frozen=True)
class GateRejection:
    """An observation dropped by a chapter-8 gate.

    ``gate`` is the first gate that failed, in the order ``"planar_angle"``,
    ``"distance"``; ``failed`` lists every gate that failed. The measured
    values and the limits are kept for logging.
    """

    marker_id: int
    camera: str
    gate: Literal["planar_angle", "distance"]
    failed: tuple[str, ...]
    planar_angle: float
    distance: float
    max_planar_angle: float
    max_distance: float


def camera_planar_angle(R_t_c: ArrayLike) -> FloatArray:
    """The "planar angle" between a marker and a camera, as Listing B.1 computes it.

    ``|pitch|`` of the roll-pitch-yaw (:func:`matrix_to_rpy`) of the camera's
    orientation in the marker frame, ``R_c_t = R_t_c^T``; in closed form
    ``asin(|R_c_t[2, 0]|) = asin(|R_t_c[0, 2]|)``: the angle between the
    camera's x axis (image right) and the marker plane. For a wall marker
    whose y axis is vertical (ALVAR: x right, y up, z out of the marker) seen
    by an upright camera, it is the horizontal angle between the marker normal
    and the camera's optical axis (line of sight); 0 when the camera faces the
    marker squarely. It depends only on the marker normal (the third column of
    ``R_t_c``), not on how the marker is turned within its plane (tags 12 and 14
    of Table A.6 share a wall with different in-plane rotations and give the
    same angle). In [0, pi/2]. Batched over (..., 3, 3).
    """
    r = validate_rotation(R_t_c, "R_t_c")
    # R_c_t[2, 0] = R_t_c[0, 2]; clip guards rounding just above 1.
    return np.arcsin(np.clip(np.abs(r[..., 0, 2]), 0.0, 1.0))


def estimate_vehicle_pose(
    observation: MarkerObservation,
    camera_mounts: Mapping[str, tuple[ArrayLike, ArrayLike]],
    marker_poses: Mapping[int, tuple[ArrayLike, ArrayLike]],
    *,
    max_planar_angle: float = 1.0,
    max_distance: float = 20.0,
) -> VehiclePoseEstimate | GateRejection:
    """The vehicle's world pose from one detection, if it passes the chapter-8 gates.

    ``camera_mounts[name] = (R_c_v, t_c_v)`` (Table 7.4), ``marker_poses[id] =
    (R_t_w, t_t_w)`` (Tables A.5-A.6). The pose is
    :func:`vehicle_pose_from_marker`. The detection is accepted when

    - ``planar_angle < max_planar_angle`` (1 rad in chapter 8), with the planar
      angle of :func:`camera_planar_angle` (Listing B.1: ``abs(p_1) <
      limit_angle``), and
    - ``distance < max_distance`` (20 m in chapter 8), where ``distance =
      |t_t_c|`` is the Euclidean camera-marker distance.

    Departure from Listing B.1 for the distance: the listing tests each
    component of the *vehicle* position in the marker frame,
    ``|t_v_t[i]| < limit_dist``, a box rather than a distance, and from the
    vehicle origin rather than the camera; the text (section 8.1.2) speaks of
    the "distance between tags and cameras", which is what is used here. The
    comparisons are strict, as in the listing: a value equal to its limit is
    rejected.

    Returns
    -------
    :class:`VehiclePoseEstimate` or :class:`GateRejection`.

    Raises
    ------
    InvalidArgumentError
        Naming ``observation`` if its camera or marker id is not in the
        mappings; naming ``camera_mounts`` / ``marker_poses`` for a malformed
        entry; naming ``max_planar_angle`` / ``max_distance`` if not positive.
    """
    if not isinstance(observation, MarkerObservation):
        raise InvalidArgumentError("observation", "must be a MarkerObservation")
    max_angle = as_positive(max_planar_angle, "max_planar_angle")
    max_dist = as_positive(max_distance, "max_distance")
    _check_mapping(camera_mounts, "camera_mounts")
    _check_mapping(marker_poses, "marker_poses")
    if observation.camera not in camera_mounts:
        raise InvalidArgumentError(
            "observation",
            f"camera {observation.camera!r} is not in camera_mounts ({sorted(camera_mounts)})",
        )
    if observation.marker_id not in marker_poses:
        raise InvalidArgumentError(
            "observation", f"marker id {observation.marker_id} is not in marker_poses"
        )
    r_cv, t_cv = _pose_pair(camera_mounts[observation.camera], "camera_mounts")
    r_tw, t_tw = _pose_pair(marker_poses[observation.marker_id], "marker_poses")
    angle = float(camera_planar_angle(observation.R_t_c))
    distance = float(np.linalg.norm(observation.t_t_c))
    failed: list[str] = []
    if not angle < max_angle:
        failed.append("planar_angle")
    if not distance < max_dist:
        failed.append("distance")
    if failed:
        gate: Literal["planar_angle", "distance"] = (
            "planar_angle" if failed[0] == "planar_angle" else "distance"
        )
        return GateRejection(
            marker_id=observation.marker_id,
            camera=observation.camera,
            gate=gate,
            failed=tuple(failed),
            planar_angle=angle,
            distance=distance,
            max_planar_angle=max_angle,
            max_distance=max_dist,
        )
    r_vw, t_vw = vehicle_pose_from_marker(
        observation.R_t_c, observation.t_t_c, r_cv, t_cv, r_tw, t_tw
    )
    return VehiclePoseEstimate(
        R_v_w=_readonly(r_vw),
        t_v_w=_readonly(t_vw),
        marker_id=observation.marker_id,
        camera=observation.camera,
        planar_angle=angle,
        distance=distance,
    )


# ---------------------------------------------------------------------------
# Frame graph
# ---------------------------------------------------------------------------


def _frame_name(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value:
        raise InvalidArgumentError(name, f"a frame name must be a non-empty str, got {value!r}")
    return value


class FrameGraph:
    """A small tf-like graph of named frames joined by rigid transforms.

    ``add(source, target, R, t)`` records ``p_target = R p_source + t``;
    ``get(a, b)`` returns ``(R_a_b, t_a_b)`` along the unique path between
    the frames (found by breadth-first search), composing and inverting the
    edges. The graph is kept a forest (as tf's tree): an edge that would close
    a cycle -- two routes between the same frames that could disagree -- is
    refused; re-adding an existing edge (either direction) replaces it.
    """

    def __init__(self) -> None:
        # _edges[a][b] = (R_a_b, t_a_b); both directions are stored.
        self._edges: dict[str, dict[str, tuple[FloatArray, FloatArray]]] = {}

    @property
    def frames(self) -> tuple[str, ...]:
        """The frame names, in the order they were first added."""
        return tuple(self._edges)

    def __contains__(self, frame: object) -> bool:
        return frame in self._edges

    def __iter__(self) -> Iterator[str]:
        return iter(self._edges)

    def __len__(self) -> int:
        return len(self._edges)

    def add(self, source: str, target: str, R: ArrayLike, t: ArrayLike) -> None:
        """Add (or replace) the transform ``p_target = R p_source + t``.

        Raises
        ------
        InvalidArgumentError
            Empty or non-str names, ``source == target``, or an edge that
            would connect two frames already connected through other frames
            (naming ``target``).
        NotARotationError, ShapeError, NonFiniteError
            For ``R`` / ``t``.
        """
        src = _frame_name(source, "source")
        dst = _frame_name(target, "target")
        if src == dst:
            raise InvalidArgumentError("target", f"a frame cannot be its own parent ({src!r})")
        r = validate_rotation(R, "R")
        if r.shape != (3, 3):
            raise ShapeError("R", f"expected shape (3, 3), got {r.shape}")
        v = as_array(t, "t", (3,))
        direct = src in self._edges and dst in self._edges[src]
        if not direct and src in self._edges and dst in self._edges and self._path(src, dst):
            raise InvalidArgumentError(
                "target",
                f"{src!r} and {dst!r} are already connected through "
                f"{' -> '.join(self._path(src, dst) or [])}; a second route would close a cycle",
            )
        r_inv, t_inv = invert(r, v)
        self._edges.setdefault(src, {})[dst] = (_readonly(r), _readonly(v))
        self._edges.setdefault(dst, {})[src] = (_readonly(r_inv), _readonly(t_inv))

    def _path(self, source: str, target: str) -> list[str] | None:
        parent: dict[str, str | None] = {source: None}
        queue = deque([source])
        while queue:
            node = queue.popleft()
            if node == target:
                path = [node]
                while (prev := parent[path[-1]]) is not None:
                    path.append(prev)
                return path[::-1]
            for nxt in self._edges[node]:
                if nxt not in parent:
                    parent[nxt] = node
                    queue.append(nxt)
        return None

    def path(self, source: str, target: str) -> list[str]:
        """The frames on the path from ``source`` to ``target``, both included."""
        src = _frame_name(source, "source")
        dst = _frame_name(target, "target")
        if src not in self._edges:
            raise InvalidArgumentError("source", f"unknown frame {src!r}")
        if dst not in self._edges:
            raise InvalidArgumentError("target", f"unknown frame {dst!r}")
        found = self._path(src, dst)
        if found is None:
            raise InvalidArgumentError("target", f"frame {dst!r} is not connected to {src!r}")
        return found

    def get(self, source: str, target: str) -> tuple[FloatArray, FloatArray]:
        """``(R_source_target, t_source_target)``: ``p_target = R p_source + t``."""
        nodes = self.path(source, target)
        r = np.eye(3)
        t = np.zeros(3)
        for a, b in itertools.pairwise(nodes):
            r_ab, t_ab = self._edges[a][b]
            r, t = compose(r_ab, t_ab, r, t)
        return r, t

    def transform(self, source: str, target: str) -> Transform:
        """:meth:`get` as a :class:`Transform`."""
        return Transform(*self.get(source, target))


def rig_frame_graph(
    camera_mounts: Mapping[str, tuple[ArrayLike, ArrayLike]],
    marker_poses: Mapping[int, tuple[ArrayLike, ArrayLike]],
    vehicle_pose: tuple[ArrayLike, ArrayLike] | None = None,
) -> FrameGraph:
    """The thesis rig as a :class:`FrameGraph`.

    Frames: ``"vehicle"``, ``"camera/<name>"`` for each ``camera_mounts[name] =
    (R_c_v, t_c_v)``, ``"world"``, ``"marker/<id>"`` for each ``marker_poses[id]
    = (R_t_w, t_t_w)``, and, when ``vehicle_pose = (R_v_w, t_v_w)`` is given, an
    edge vehicle -> world joining the two halves.
    """
    graph = FrameGraph()
    _check_mapping(camera_mounts, "camera_mounts")
    _check_mapping(marker_poses, "marker_poses")
    for cam_name, pair in camera_mounts.items():
        r, t = _pose_pair(pair, "camera_mounts")
        graph.add(f"camera/{cam_name}", "vehicle", r, t)
    for marker_id, pair in marker_poses.items():
        r, t = _pose_pair(pair, "marker_poses")
        graph.add(f"marker/{marker_id}", "world", r, t)
    if vehicle_pose is not None:
        r, t = _pose_pair(vehicle_pose, "vehicle_pose")
        graph.add("vehicle", "world", r, t)
    return graph
