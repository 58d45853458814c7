"""Pinhole camera model, intrinsics and lens distortion (thesis chapter 3).

Giacomazzo, Padova 2020, section 3.1 (pinhole model, eqs 3.1-3.3) and 3.2
(calibration: intrinsic matrix eq 3.4, standard projection eq 3.5, camera
matrix eqs 3.6-3.8), with the camera of Table 7.3.

Conventions
-----------
- Points in the camera *optical* frame (REP-103 ``*_optical``): z forward
  along the optical axis, x right, y down; metres.
- Pixels ``(u, v)``: u to the right, v down, in pixels. Where the pixel
  *centres* sit (integers or half-integers) is a property of the intrinsics
  (see :func:`intrinsics_from_fov`), not of these functions.
- Extrinsics ``R, T`` map world coordinates to camera coordinates,
  ``x = R X + T`` (eq 3.8; the sentence around eq 3.7 says the opposite, the
  equation is the one used -- errata).
- Distortion is the OpenCV / ROS ``camera_info`` "plumb_bob" model with the
  coefficients ``(k1, k2, p1, p2, k3)`` in that order, applied to normalized
  coordinates ``(x/z, y/z)`` before the intrinsic matrix.

Shapes
------
Every point function is batched: it takes ``(N, 3)`` (or ``(N, 2)`` pixels)
and returns ``(N, ...)``; a single point of shape ``(3,)`` (or ``(2,)``) is
also accepted and gives a result without the leading axis. ``N = 0`` is
allowed and gives empty results.

Errors
------
Bad input raises a :class:`agvloc.reference.errors.LocalizationError` subclass that
names the argument: :class:`~agvloc.reference.errors.ShapeError`,
:class:`~agvloc.reference.errors.NonFiniteError`,
:class:`~agvloc.reference.errors.InvalidArgumentError` (non-positive focal length,
bad image size...), :class:`~agvloc.reference.errors.NotARotationError`, and
:class:`~agvloc.reference.errors.DegenerateGeometryError` for points on or behind
the camera plane and for distortion that cannot be inverted.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError
from agvloc.reference.validation import MAX_SIZE, as_array, as_positive, as_rotation, as_scalar

__all__ = [
    "THESIS_HFOV",
    "THESIS_IMAGE_SIZE",
    "Intrinsics",
    "PrincipalPoint",
    "back_project",
    "back_project_to_depth",
    "camera_matrix",
    "distort_normalized",
    "distort_pixels",
    "frontal_project",
    "intrinsic_matrix",
    "intrinsics_from_fov",
    "pinhole_project",
    "point_depth",
    "project_points",
    "project_points_masked",
    "standard_projection_matrix",
    "thesis_camera",
    "undistort_normalized",
    "undistort_pixels",
    "world_to_camera",
]

FloatArray = NDArray[np.float64]

#: Principal-point conventions accepted by :func:`intrinsics_from_fov`.
PrincipalPoint = Literal["pixel_center", "gazebo"]

#: Table 7.3: frame resolution (width, height) in pixels.
THESIS_IMAGE_SIZE = (800, 800)
#: Table 7.3: horizontal field of view in radians (80 degrees).
THESIS_HFOV = 1.3962634

#: Absolute tolerance for the structural zeros and the 1 of an intrinsic matrix.
_K_TOLERANCE = 1e-9

#: Points per block in the projection and undistortion loops: each block's
#: temporaries stay in the CPU cache, which makes 1e6-point batches several
#: times faster than whole-array numpy expressions (memory bandwidth, not
#: arithmetic, is the limit, the more so on a shared machine).
_BLOCK = 1 << 14


# ---------------------------------------------------------------------------
# Input helpers
# ---------------------------------------------------------------------------


def _as_points(value: ArrayLike, name: str, dim: int) -> tuple[FloatArray, bool]:
    """Return ``value`` as an (N, dim) array and whether it was a single point."""
    arr = as_array(value, name)
    if arr.ndim == 1 and arr.shape[0] == dim:
        return arr.reshape(1, dim), True
    return as_array(arr, name, (None, dim)), False


def _restore(result: FloatArray, single: bool) -> FloatArray:
    return result[0] if single else result


def _check_output(result: FloatArray, name: str) -> FloatArray:
    """Raise instead of returning the inf/NaN of a float64 overflow."""
    if not np.all(np.isfinite(result)):
        raise InvalidArgumentError(name, "values so large that the result overflows float64")
    return result


def _as_image_size(value: Any, name: str) -> int:
    if isinstance(value, bool | np.bool_):
        raise InvalidArgumentError(name, f"must be a positive integer, got {value!r}")
    try:
        size = operator.index(value)
    except TypeError:
        raise InvalidArgumentError(name, f"must be a positive integer, got {value!r}") from None
    if size <= 0:
        raise InvalidArgumentError(name, f"must be a positive integer, got {size}")
    if size > MAX_SIZE:  # no sensor has 10^7 pixels a side; larger ints overflow floats
        raise InvalidArgumentError(name, f"too large: must be <= {MAX_SIZE}")
    return int(size)


def _as_coefficients(value: ArrayLike | None, name: str) -> FloatArray | None:
    """Return plumb_bob coefficients (k1, k2, p1, p2, k3), or None for none."""
    if value is None:
        return None
    return as_array(value, name, (5,))


# ---------------------------------------------------------------------------
# Intrinsics (eq 3.4)
# ---------------------------------------------------------------------------


def intrinsic_matrix(
    f: float, s_x: float, s_y: float, s_theta: float, o_x: float, o_y: float
) -> FloatArray:
    """Intrinsic matrix ``K = K_s K_f`` of eq 3.4, with the skew corrected.

    ``K = [[f s_x, f s_theta, o_x], [0, f s_y, o_y], [0, 0, 1]]``.

    Departure from the print: eq 3.4 puts ``S_y`` in row 1, column 2 of
    ``K_s``; that entry is the skew ``S_theta``, which the text defines and
    then never uses (errata).

    Parameters
    ----------
    f:
        Focal length (> 0), in the unit that ``s_x, s_y`` convert to pixels.
    s_x, s_y:
        Pixel scale factors (> 0), pixels per unit of ``f``.
    s_theta:
        Skew factor (any finite value, usually 0).
    o_x, o_y:
        Principal point offset in pixels.
    """
    f = as_positive(f, "f")
    s_x = as_positive(s_x, "s_x")
    s_y = as_positive(s_y, "s_y")
    s_theta = as_scalar(s_theta, "s_theta")
    o_x = as_scalar(o_x, "o_x")
    o_y = as_scalar(o_y, "o_y")
    k_s = np.array([[s_x, s_theta, o_x], [0.0, s_y, o_y], [0.0, 0.0, 1.0]])
    k_f = np.diag([f, f, 1.0])
    return _check_output(k_s @ k_f, "f")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics: focal lengths, principal point, skew, image size.

    ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` (eq 3.4 with
    ``fx = f s_x``, ``fy = f s_y``, ``skew = f s_theta``, ``(cx, cy) = (o_x, o_y)``).
    All values in pixels. ``width`` and ``height`` are optional (None when the
    image size is not known).

    Raises
    ------
    InvalidArgumentError
        ``fx`` or ``fy`` not positive, ``width``/``height`` not positive ints.
    NonFiniteError
        Any value NaN or infinite.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        # frozen: normalise the stored values once, here.
        object.__setattr__(self, "fx", as_positive(self.fx, "fx"))
        object.__setattr__(self, "fy", as_positive(self.fy, "fy"))
        object.__setattr__(self, "cx", as_scalar(self.cx, "cx"))
        object.__setattr__(self, "cy", as_scalar(self.cy, "cy"))
        object.__setattr__(self, "skew", as_scalar(self.skew, "skew"))
        if self.width is not None:
            object.__setattr__(self, "width", _as_image_size(self.width, "width"))
        if self.height is not None:
            object.__setattr__(self, "height", _as_image_size(self.height, "height"))

    @property
    def matrix(self) -> FloatArray:
        """The 3x3 intrinsic matrix K (a new array on every call)."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(
        cls, K: ArrayLike, width: int | None = None, height: int | None = None
    ) -> Intrinsics:
        """Intrinsics from a 3x3 upper-triangular K with ``K[2,2] = 1``.

        Raises
        ------
        ShapeError, NonFiniteError
            K is not a finite 3x3 array.
        InvalidArgumentError
            K is not of the form ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with
            ``fx, fy > 0``.
        """
        k = _validate_k(K, "K")
        return cls(
            fx=float(k[0, 0]),
            fy=float(k[1, 1]),
            cx=float(k[0, 2]),
            cy=float(k[1, 2]),
            skew=float(k[0, 1]),
            width=width,
            height=height,
        )


def _validate_k(K: ArrayLike, name: str) -> FloatArray:
    k = as_array(K, name, (3, 3))
    structural = np.array([k[1, 0], k[2, 0], k[2, 1], k[2, 2] - 1.0])
    if np.any(np.abs(structural) > _K_TOLERANCE):
        raise InvalidArgumentError(
            name, "not an intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
        )
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise InvalidArgumentError(
            name, f"focal lengths must be positive, got fx={k[0, 0]!r}, fy={k[1, 1]!r}"
        )
    return k


def _as_intrinsics(K: Intrinsics | ArrayLike, name: str) -> Intrinsics:
    if isinstance(K, Intrinsics):
        return K
    k = _validate_k(K, name)
    return Intrinsics(
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        skew=float(k[0, 1]),
    )


def intrinsics_from_fov(
    width: int, height: int, hfov: float, principal_point: PrincipalPoint
) -> Intrinsics:
    """Intrinsics of an ideal (simulated) camera from its image size and field of view.

    ``f = width / (2 tan(hfov / 2))`` and ``fx = fy = f`` (square pixels, as
    Gazebo's camera sensor). The principal point depends on a convention the
    caller must choose:

    - ``"pixel_center"``: ``cx = (width - 1)/2``, ``cy = (height - 1)/2``, the
      geometric image centre when pixel centres lie on integer coordinates
      (the OpenCV convention; 399.5 for 800 pixels).
    - ``"gazebo"``: ``cx = (width + 1)/2``, ``cy = (height + 1)/2``, what the
      Gazebo ROS camera plugin (the thesis's simulator) publishes in its
      ``camera_info`` (400.5 for 800 pixels; errata, "Camera (chapter 3)").

    Raises
    ------
    InvalidArgumentError
        ``width``/``height`` not positive integers, ``hfov`` not in (0, pi),
        or ``principal_point`` not one of the two conventions.
    """
    w = _as_image_size(width, "width")
    h = _as_image_size(height, "height")
    fov = as_scalar(hfov, "hfov")
    if not 0.0 < fov < math.pi:
        raise InvalidArgumentError("hfov", f"must be in (0, pi) radians, got {fov!r}")
    half_tan = math.tan(fov / 2.0)
    if not 0.0 < half_tan < math.inf or not math.isfinite(w / (2.0 * half_tan)):
        # a subnormal field of view: the focal length would overflow float64
        raise InvalidArgumentError("hfov", f"too small: the focal length overflows, got {fov!r}")
    f = w / (2.0 * half_tan)
    if not isinstance(principal_point, str):
        raise InvalidArgumentError(
            "principal_point", f"must be 'pixel_center' or 'gazebo', got {principal_point!r}"
        )
    if principal_point == "pixel_center":
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    elif principal_point == "gazebo":
        cx, cy = (w + 1) / 2.0, (h + 1) / 2.0
    else:
        raise InvalidArgumentError(
            "principal_point",
            f"must be 'pixel_center' or 'gazebo', got {principal_point!r}",
        )
    return Intrinsics(fx=f, fy=f, cx=cx, cy=cy, skew=0.0, width=w, height=h)


def thesis_camera(principal_point: PrincipalPoint) -> Intrinsics:
    """The camera of Table 7.3: 800 x 800 pixels, hfov 1.3962634 rad.

    ``f = 800 / (2 tan(0.6981317)) = 476.7014`` px; ``cx = cy = 400.5`` with
    ``"gazebo"``, ``399.5`` with ``"pixel_center"`` (see
    :func:`intrinsics_from_fov`). Table 7.3 gives no distortion (Gazebo's
    ideal camera).
    """
    width, height = THESIS_IMAGE_SIZE
    return intrinsics_from_fov(width, height, THESIS_HFOV, principal_point)


# ---------------------------------------------------------------------------
# Projection matrices (eqs 3.5, 3.7, 3.8)
# ---------------------------------------------------------------------------


def standard_projection_matrix() -> FloatArray:
    """The standard perspective matrix ``Pi0 = [I | 0]`` (3x4) of eq 3.5."""
    return np.eye(3, 4)


def camera_matrix(K: Intrinsics | ArrayLike, R: ArrayLike, T: ArrayLike) -> FloatArray:
    """Camera matrix ``P = K Pi0 G`` (3x4), eq 3.7.

    ``G = [[R, T], [0, 1]]`` maps world to camera coordinates, ``x = R X + T``
    (eq 3.8; errata). ``P`` maps homogeneous world points to homogeneous pixels
    *up to scale*: ``lambda [u, v, 1]^T = P [X, 1]^T`` with ``lambda`` the depth
    (the print drops lambda, errata), so pixels are ``P X / (P X)[2]``.
    """
    k = _as_intrinsics(K, "K").matrix
    r = _rotation(R)
    t = as_array(T, "T", (3,))
    g = np.eye(4)
    g[:3, :3] = r
    g[:3, 3] = t
    return _check_output(k @ standard_projection_matrix() @ g, "T")


def _rotation(R: ArrayLike) -> FloatArray:
    """One 3x3 rotation named ``R`` (huge entries must not warn from det)."""
    with np.errstate(over="ignore", invalid="ignore"):
        r = as_rotation(R, "R")
    return as_array(r, "R", (3, 3))


def _extrinsics(
    R: ArrayLike | None, T: ArrayLike | None
) -> tuple[FloatArray | None, FloatArray | None]:
    r = None if R is None else _rotation(R)
    t = None if T is None else as_array(T, "T", (3,))
    return r, t


def _to_camera(points: FloatArray, r: FloatArray | None, t: FloatArray | None) -> FloatArray:
    # x = R X + T (eq 3.8). ``X @ R^T`` is a single BLAS call for the batch.
    if r is None:
        return points if t is None else points + t
    cam = points @ r.T
    if t is not None:
        cam += t  # in place: cam is a fresh array
    return cam


def world_to_camera(points: ArrayLike, R: ArrayLike, T: ArrayLike) -> FloatArray:
    """World points to the camera frame, ``x = R X + T`` (eq 3.8).

    ``points``: (N, 3) or (3,) in metres; ``R`` (3, 3) rotation; ``T`` (3,).
    Returns the same shape as ``points``.
    """
    pts, single = _as_points(points, "points", 3)
    r = _rotation(R)
    t = as_array(T, "T", (3,))
    with np.errstate(over="ignore", invalid="ignore"):
        cam = _check_output(_to_camera(pts, r, t), "points")
    return _restore(cam, single)


def point_depth(points: ArrayLike, R: ArrayLike, T: ArrayLike) -> FloatArray:
    """Depth ``x3`` of world points in the camera frame (the ``lambda`` of eq 3.7).

    Returns (N,) for (N, 3) input, a numpy float for a single (3,) point.
    Positive in front of the camera.
    """
    pts, single = _as_points(points, "points", 3)
    r = _rotation(R)
    t = as_array(T, "T", (3,))
    with np.errstate(over="ignore", invalid="ignore"):
        depth = _check_output(pts @ r[2] + t[2], "points")
    return depth[0] if single else depth


# ---------------------------------------------------------------------------
# Ideal pinhole (eqs 3.1-3.3)
# ---------------------------------------------------------------------------


def _image_plane(points_camera: ArrayLike, f: float, sign: float) -> FloatArray:
    pts, single = _as_points(points_camera, "points_camera", 3)
    focal = as_positive(f, "f")
    depth = pts[:, 2]
    bad = depth <= 0.0
    if np.any(bad):
        _raise_behind("points_camera", depth, bad, 0.0)
    with np.errstate(over="ignore"):
        y = (sign * focal) * pts[:, :2] / depth[:, None]
    return _restore(_check_output(y, "points_camera"), single)


def pinhole_project(points_camera: ArrayLike, f: float) -> FloatArray:
    """Physical pinhole projection ``y = -(f / x3) (x1, x2)``, eq 3.1.

    The image of a physical pinhole camera is rotated by pi, hence the minus.
    ``points_camera`` (N, 3) or (3,) in the camera frame, ``f`` > 0 in the unit
    of the result. Points must be in front of the pinhole (``x3 > 0``): a point
    with ``x3 <= 0`` has no image on the sensor behind the pinhole and raises
    :class:`~agvloc.reference.errors.DegenerateGeometryError` naming ``points_camera``
    (the same rule as :func:`frontal_project`, so the two differ only by sign).
    """
    return _image_plane(points_camera, f, -1.0)


def frontal_project(points_camera: ArrayLike, f: float) -> FloatArray:
    """Frontal pinhole projection ``y = (f / x3) (x1, x2)``, eqs 3.2-3.3.

    The image plane at ``+f`` gives an unrotated image. Points with
    ``x3 <= 0`` raise :class:`~agvloc.reference.errors.DegenerateGeometryError`
    naming ``points_camera``.
    """
    return _image_plane(points_camera, f, 1.0)


# ---------------------------------------------------------------------------
# Lens distortion (OpenCV / ROS plumb_bob)
# ---------------------------------------------------------------------------


def _distort(x: FloatArray, y: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """plumb_bob: radial ``1 + k1 r^2 + k2 r^4 + k3 r^6`` plus tangential p1, p2."""
    k1, k2, p1, p2, k3 = (float(v) for v in c)
    xx = x * x
    yy = y * y
    xy = x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx)
    yd = y * radial + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy
    return xd, yd


def distort_normalized(xy: ArrayLike, coeffs: ArrayLike) -> FloatArray:
    """Apply plumb_bob distortion to normalized image coordinates.

    With ``r^2 = x^2 + y^2`` (OpenCV ``projectPoints``, ROS ``camera_info``)::

        x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
        y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

    ``xy``: (N, 2) or (2,) normalized coordinates ``(x/z, y/z)``;
    ``coeffs``: ``(k1, k2, p1, p2, k3)``, exactly 5 values.
    """
    pts, single = _as_points(xy, "xy", 2)
    c = as_array(coeffs, "coeffs", (5,))
    out = np.empty_like(pts)
    with np.errstate(over="ignore", invalid="ignore"):
        out[:, 0], out[:, 1] = _distort(pts[:, 0], pts[:, 1], c)
    return _restore(_check_output(out, "xy"), single)


def _undistort(
    pts: FloatArray, c: FloatArray, name: str, max_iterations: int, tolerance: float
) -> FloatArray:
    """Invert plumb_bob block by block (cache-sized blocks, see ``_BLOCK``)."""
    out = np.empty_like(pts)
    failed = np.zeros(pts.shape[0], dtype=bool)
    for start in range(0, pts.shape[0], _BLOCK):
        stop = min(start + _BLOCK, pts.shape[0])
        out[start:stop], failed[start:stop] = _undistort_block(
            pts[start:stop], c, max_iterations, tolerance
        )
    if np.any(failed):
        first = int(np.flatnonzero(failed)[0])
        raise DegenerateGeometryError(
            name,
            f"undistortion did not converge for {int(failed.sum())} of {pts.shape[0]} points "
            f"(first index {first}) within {max_iterations} iterations: the distortion model "
            "is not invertible there",
        )
    return out


def _undistort_block(
    pts: FloatArray, c: FloatArray, max_iterations: int, tolerance: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Invert plumb_bob by Newton's method, batched, until every point converges.

    Each iteration evaluates the residual and the Jacobian at the current
    iterate and takes the Newton step for every point still usable; the loop
    stops once every point's residual is within tolerance, after applying that
    last (tiny) step, which takes a converged point to near machine precision.
    """
    k1, k2, p1, p2, k3 = (float(v) for v in c)
    target_x = pts[:, 0]
    target_y = pts[:, 1]
    # Converged when the re-distorted point is within tolerance of the input,
    # relative to the size of the coordinates (float64 cannot do better).
    limit = tolerance * np.maximum(1.0, np.hypot(target_x, target_y))
    x = target_x.copy()  # start from the distorted point, as OpenCV does
    y = target_y.copy()
    failed = np.zeros(pts.shape[0], dtype=bool)
    converged = np.zeros(pts.shape[0], dtype=bool)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for _ in range(max_iterations + 1):
            xd, yd = _distort(x, y, c)
            ex = xd - target_x
            ey = yd - target_y
            converged = np.maximum(np.abs(ex), np.abs(ey)) <= limit
            # Jacobian of the distortion map (its off-diagonal terms are equal).
            xx, yy, xy = x * x, y * y, x * y
            r2 = xx + yy
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            j00 = radial + 2.0 * xx * dradial + 2.0 * p1 * y + 6.0 * p2 * x
            j01 = 2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y
            j11 = radial + 2.0 * yy * dradial + 6.0 * p1 * y + 2.0 * p2 * x
            det = j00 * j11 - j01 * j01
            # det <= 0: past the fold of the model, where it has no unique inverse.
            failed |= ~(np.isfinite(det) & (det > 0.0) & np.isfinite(ex) & np.isfinite(ey))
            usable = ~failed
            inv = np.where(usable, 1.0 / det, 0.0)
            x = np.where(usable, x - inv * (j11 * ex - j01 * ey), x)
            y = np.where(usable, y - inv * (j00 * ey - j01 * ex), y)
            if np.all(converged | failed):
                break
    failed |= ~converged
    out = np.empty_like(pts)
    out[:, 0] = x
    out[:, 1] = y
    return out, failed


def _iteration_args(max_iterations: Any, tolerance: Any) -> tuple[int, float]:
    if isinstance(max_iterations, bool | np.bool_):
        raise InvalidArgumentError("max_iterations", "must be a positive integer")
    try:
        n = operator.index(max_iterations)
    except TypeError:
        raise InvalidArgumentError(
            "max_iterations", f"must be a positive integer, got {max_iterations!r}"
        ) from None
    if n <= 0:
        raise InvalidArgumentError("max_iterations", f"must be a positive integer, got {n}")
    if n > MAX_SIZE:
        raise InvalidArgumentError("max_iterations", f"too large: must be <= {MAX_SIZE}")
    tol = as_positive(tolerance, "tolerance")
    return int(n), tol


def undistort_normalized(
    xy: ArrayLike,
    coeffs: ArrayLike,
    *,
    max_iterations: int = 50,
    tolerance: float = 1e-12,
) -> FloatArray:
    """Invert :func:`distort_normalized`: the undistorted normalized coordinates.

    Newton's method on the 2x2 distortion map, started at the distorted point
    and run until every point has ``max |distort(x) - xy| <= tolerance * max(1,
    |xy|)``, plus the one Newton step computed there (quadratic convergence
    makes the result accurate to a few ulps).
    OpenCV's ``undistortPoints`` by default runs a fixed 5 fixed-point
    iterations without checking convergence; this iterates to the tolerance.

    Raises
    ------
    DegenerateGeometryError
        (naming ``xy``) when a point does not converge within
        ``max_iterations``, or the iteration crosses the fold of the model
        (Jacobian determinant <= 0) where the distortion has no unique inverse.
    InvalidArgumentError
        ``max_iterations`` not a positive int, ``tolerance`` not positive.
    """
    pts, single = _as_points(xy, "xy", 2)
    c = as_array(coeffs, "coeffs", (5,))
    n, tol = _iteration_args(max_iterations, tolerance)
    return _restore(_undistort(pts, c, "xy", n, tol), single)


def _pixels_to_normalized(pix: FloatArray, k: Intrinsics) -> FloatArray:
    out = np.empty_like(pix)
    y = (pix[:, 1] - k.cy) / k.fy
    out[:, 1] = y
    out[:, 0] = (pix[:, 0] - k.cx - k.skew * y) / k.fx
    return out


def _normalized_to_pixels(xn: FloatArray, yn: FloatArray, k: Intrinsics) -> FloatArray:
    out = np.empty((xn.shape[0], 2))
    out[:, 0] = k.fx * xn + k.skew * yn + k.cx
    out[:, 1] = k.fy * yn + k.cy
    return out


def distort_pixels(pixels: ArrayLike, K: Intrinsics | ArrayLike, coeffs: ArrayLike) -> FloatArray:
    """Distort ideal pixels: ``K distort(K^-1 pixels)``.

    OpenCV / ROS plumb_bob model, not printed in the thesis (its camera of Table 7.3 is ideal).

    ``pixels`` (N, 2) or (2,); ``K`` an :class:`Intrinsics` or a 3x3 matrix;
    ``coeffs`` ``(k1, k2, p1, p2, k3)``.
    """
    pix, single = _as_points(pixels, "pixels", 2)
    k = _as_intrinsics(K, "K")
    c = as_array(coeffs, "coeffs", (5,))
    with np.errstate(over="ignore", invalid="ignore"):
        xn = _pixels_to_normalized(pix, k)
        xd, yd = _distort(xn[:, 0], xn[:, 1], c)
        out = _normalized_to_pixels(xd, yd, k)
    return _restore(_check_output(out, "pixels"), single)


def undistort_pixels(
    pixels: ArrayLike,
    K: Intrinsics | ArrayLike,
    coeffs: ArrayLike,
    *,
    max_iterations: int = 50,
    tolerance: float = 1e-12,
) -> FloatArray:
    """Undistort observed pixels: ``K undistort(K^-1 pixels)``.

    The same as OpenCV ``undistortPoints(pixels, K, coeffs, P=K)`` iterated to
    convergence (see :func:`undistort_normalized`, whose errors it raises
    naming ``pixels``).
    """
    pix, single = _as_points(pixels, "pixels", 2)
    k = _as_intrinsics(K, "K")
    c = as_array(coeffs, "coeffs", (5,))
    n, tol = _iteration_args(max_iterations, tolerance)
    with np.errstate(over="ignore", invalid="ignore"):
        xn = _check_output(_pixels_to_normalized(pix, k), "pixels")
    und = _undistort(xn, c, "pixels", n, tol)
    with np.errstate(over="ignore", invalid="ignore"):
        out = _normalized_to_pixels(und[:, 0], und[:, 1], k)
    return _restore(_check_output(out, "pixels"), single)


# ---------------------------------------------------------------------------
# Full projection (eqs 3.6-3.8) and back-projection
# ---------------------------------------------------------------------------


def _raise_behind(name: str, depth: FloatArray, bad: NDArray[np.bool_], min_depth: float) -> None:
    first = int(np.flatnonzero(bad)[0])
    raise DegenerateGeometryError(
        name,
        f"{int(bad.sum())} of {depth.shape[0]} points at depth <= {min_depth:g} m "
        f"(on or behind the camera plane; first index {first}, depth {depth[first]:.6g})",
    )


def _project_camera(cam: FloatArray, k: Intrinsics, coeffs: FloatArray | None) -> FloatArray:
    """Pixels of camera-frame points: divide by depth (lambda), distort, apply K."""
    inv_depth = 1.0 / cam[:, 2]
    xn = cam[:, 0] * inv_depth
    yn = cam[:, 1] * inv_depth
    if coeffs is not None:
        xn, yn = _distort(xn, yn, coeffs)
    return _normalized_to_pixels(xn, yn, k)


def _project_blocks(
    points: ArrayLike,
    K: Intrinsics | ArrayLike,
    R: ArrayLike | None,
    T: ArrayLike | None,
    distortion: ArrayLike | None,
    min_depth: float,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], bool]:
    """Validate, then project block by block: ``(pixels, depth, in_front, single)``.

    Pixels of points with ``depth <= min_depth`` are NaN. Raises the overflow
    error naming ``points`` if an in-front pixel is not finite.
    """
    pts, single = _as_points(points, "points", 3)
    k = _as_intrinsics(K, "K")
    r, t = _extrinsics(R, T)
    coeffs = _as_coefficients(distortion, "distortion")
    md = as_positive(min_depth, "min_depth", allow_zero=True)
    n = pts.shape[0]
    pix = np.empty((n, 2))
    depth = np.empty(n)
    in_front = np.empty(n, dtype=bool)
    finite = True
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for start in range(0, n, _BLOCK):
            stop = min(start + _BLOCK, n)
            cam = _to_camera(pts[start:stop], r, t)
            d = cam[:, 2]
            depth[start:stop] = d
            front = d > md
            in_front[start:stop] = front
            if front.all():
                block = _project_camera(cam, k, coeffs)
            else:
                block = np.full((stop - start, 2), np.nan)
                block[front] = _project_camera(cam[front], k, coeffs)
            pix[start:stop] = block
            finite = finite and bool(np.isfinite(block[front]).all())
    if not finite or not np.isfinite(depth).all():
        raise InvalidArgumentError("points", "values so large that the result overflows float64")
    return pix, depth, in_front, single


def project_points(
    points: ArrayLike,
    K: Intrinsics | ArrayLike,
    R: ArrayLike | None = None,
    T: ArrayLike | None = None,
    distortion: ArrayLike | None = None,
    *,
    min_depth: float = 0.0,
) -> FloatArray:
    """Project world points to pixels, eqs 3.6-3.8 with the depth division.

    ``lambda [u, v, 1]^T = K Pi0 G [X, 1]^T`` with ``lambda = x3``, the depth
    of the point in the camera frame: the print writes an equality and drops
    lambda (errata); pixels are ``K (x1/x3, x2/x3, 1)``, with the plumb_bob
    distortion of ``distortion`` applied to ``(x1/x3, x2/x3)`` first when given
    (the OpenCV ``projectPoints`` order).

    Parameters
    ----------
    points:
        (N, 3) or (3,) world points in metres.
    K:
        :class:`Intrinsics` or a 3x3 intrinsic matrix.
    R, T:
        World-to-camera rotation (3, 3) and translation (3,), ``x = R X + T``;
        None means identity / zero (points already in the camera frame).
    distortion:
        ``(k1, k2, p1, p2, k3)`` or None for an ideal camera.
    min_depth:
        Points must have depth ``> min_depth`` (>= 0, metres).

    Returns
    -------
    (N, 2) or (2,) pixels ``(u, v)``.

    Raises
    ------
    DegenerateGeometryError
        Naming ``points``, when any point has depth ``<= min_depth``; the
        message gives how many and the first index. Use
        :func:`project_points_masked` to project the others anyway.
    """
    pix, depth, in_front, single = _project_blocks(points, K, R, T, distortion, min_depth)
    if not in_front.all():
        _raise_behind("points", depth, ~in_front, float(min_depth))
    return _restore(pix, single)


def project_points_masked(
    points: ArrayLike,
    K: Intrinsics | ArrayLike,
    R: ArrayLike | None = None,
    T: ArrayLike | None = None,
    distortion: ArrayLike | None = None,
    *,
    min_depth: float = 0.0,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Like :func:`project_points`, but never raises for points behind the camera.

    Eqs 3.6-3.8, as :func:`project_points`.

    Returns ``(pixels, depth, in_front)``: ``pixels`` (N, 2), ``depth`` (N,)
    the camera-frame ``x3``, ``in_front`` (N,) bool, True where
    ``depth > min_depth``. Pixels of points that are not in front are NaN --
    explicitly, and flagged False in ``in_front``; every other pixel is finite.
    A single (3,) point gives shapes (2,), (), ().
    """
    pix, depth, in_front, single = _project_blocks(points, K, R, T, distortion, min_depth)
    # The NaN of points not in front are the documented mask; any other must not be.
    _check_output(pix[in_front], "points")
    _check_output(depth, "points")
    if single:
        return pix[0], depth[0], in_front[0]
    return pix, depth, in_front


def back_project(
    pixels: ArrayLike, K: Intrinsics | ArrayLike, distortion: ArrayLike | None = None
) -> FloatArray:
    """Rays through pixels, in the camera optical frame, scaled to ``z = 1``.

    The inverse of eq 3.3: only the ratios ``x1/x3, x2/x3`` are recoverable
    from one image (section 3.1.1). With ``distortion`` the pixels are first
    undistorted (:func:`undistort_normalized`; its errors name ``pixels``).
    Returns (N, 3) or (3,) ``[x/z, y/z, 1]``.
    """
    pix, single = _as_points(pixels, "pixels", 2)
    k = _as_intrinsics(K, "K")
    coeffs = _as_coefficients(distortion, "distortion")
    with np.errstate(over="ignore", invalid="ignore"):
        xn = _check_output(_pixels_to_normalized(pix, k), "pixels")
    if coeffs is not None:
        xn = _undistort(xn, coeffs, "pixels", 50, 1e-12)
    rays = np.ones((pix.shape[0], 3))
    rays[:, :2] = xn
    return _restore(rays, single)


def back_project_to_depth(
    pixels: ArrayLike,
    depth: ArrayLike,
    K: Intrinsics | ArrayLike,
    distortion: ArrayLike | None = None,
) -> FloatArray:
    """Camera-frame points at the given depths ``z`` through the given pixels.

    Eq 3.3 inverted with the depth known (section 3.1.1: one image gives only the ratios).

    ``depth`` is a positive scalar or an (N,) array (one per pixel), in metres
    along the optical axis (``x3``, not the range along the ray). Returns
    (N, 3) or (3,). Inverse of :func:`project_points` with ``R, T = None``.
    """
    pix, single = _as_points(pixels, "pixels", 2)
    d = as_array(depth, "depth")
    if d.ndim > 1 or (d.ndim == 1 and d.shape[0] != pix.shape[0]):
        raise InvalidArgumentError(
            "depth", f"expected a scalar or shape ({pix.shape[0]},), got {d.shape}"
        )
    if np.any(d <= 0.0):
        raise InvalidArgumentError("depth", "depths must be positive (in front of the camera)")
    rays = back_project(pix, K, distortion)
    with np.errstate(over="ignore", invalid="ignore"):
        pts = rays * (d[:, None] if d.ndim == 1 else d)
    return _restore(_check_output(pts, "depth"), single)
