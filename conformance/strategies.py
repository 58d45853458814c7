"""Hypothesis strategies for localization data, exported for reuse.

Everything is plain numpy (float64) so the strategies fit any implementation's
tests::

    from hypothesis import given
    from agvloc.conformance import strategies as st_loc

    @given(st_loc.rotations(), st_loc.translations())
    def test_my_inverse(R, t): ...

Conventions: rotation matrices are proper (det +1); quaternions are
(x, y, z, w); intrinsics are 3x3 upper-triangular K with positive focal
lengths; points "in front" have depth between ``min_depth`` and ``max_depth``
metres in the camera optical frame (z forward, x right, y down).
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

__all__ = [
    "distortions",
    "half_turns",
    "intrinsics",
    "marker_sightings",
    "points_in_view",
    "poses",
    "quaternions",
    "rotations",
    "rpy_angles",
    "translations",
]


def _floats(lo: float, hi: float, exclude_min: bool = False) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, exclude_min=exclude_min)


@st.composite
def quaternions(draw: st.DrawFn, unit: bool = True) -> np.ndarray:
    """Quaternions (x, y, z, w), uniform over rotations when ``unit`` (else scaled)."""
    v = np.array(draw(st.lists(_floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(v) < 1e-3:
        v = np.array([0.0, 0.0, 0.0, 1.0])
    q = v / np.linalg.norm(v)
    if not unit:
        q = q * draw(_floats(0.01, 100.0))
    return q


@st.composite
def half_turns(draw: st.DrawFn) -> np.ndarray:
    """Rotations by (nearly) 180 degrees about a random axis: w = 0 or tiny.

    These break conversions that divide by w (Listing B.1's ``4 w``).
    """
    axis = np.array(draw(st.lists(_floats(-1, 1), min_size=3, max_size=3)))
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([1.0, 0.0, 0.0])
    axis = axis / np.linalg.norm(axis)
    angle = np.pi - draw(st.sampled_from([0.0, 1e-12, 1e-9, 1e-6, 1e-3]))
    return Rotation.from_rotvec(axis * angle).as_matrix()


@st.composite
def rotations(draw: st.DrawFn, include_half_turns: bool = True) -> np.ndarray:
    """Proper rotation matrices: uniform, plus the axis-aligned and half-turn edge cases."""
    kind = draw(st.sampled_from(["uniform", "uniform", "uniform", "axis", "half"]))
    if kind == "axis":
        axis = draw(st.sampled_from(["x", "y", "z"]))
        angle = draw(st.sampled_from([0.0, np.pi / 2, np.pi, -np.pi / 2]))
        return Rotation.from_euler(axis, angle).as_matrix()
    if kind == "half" and include_half_turns:
        return draw(half_turns())
    return Rotation.from_quat(draw(quaternions())).as_matrix()


def translations(scale: float = 100.0) -> st.SearchStrategy[np.ndarray]:
    """Translations (3,) with components in [-scale, scale] metres."""
    return st.lists(_floats(-scale, scale), min_size=3, max_size=3).map(np.array)


def poses(scale: float = 100.0) -> st.SearchStrategy[tuple[np.ndarray, np.ndarray]]:
    """Rigid transforms (R (3,3), t (3,))."""
    return st.tuples(rotations(), translations(scale))


@st.composite
def rpy_angles(draw: st.DrawFn, pitch_margin: float = 1e-3) -> np.ndarray:
    """(roll, pitch, yaw) with roll, yaw in (-pi, pi] and |pitch| <= pi/2 - pitch_margin."""
    roll = draw(_floats(-np.pi, np.pi, exclude_min=True))
    yaw = draw(_floats(-np.pi, np.pi, exclude_min=True))
    pitch = draw(_floats(-np.pi / 2 + pitch_margin, np.pi / 2 - pitch_margin))
    return np.array([roll, pitch, yaw])


@st.composite
def intrinsics(draw: st.DrawFn, skew: bool = False) -> np.ndarray:
    """3x3 intrinsic matrices: f 100..2000 px, aspect 0.8..1.25, principal point 0..2000."""
    fx = draw(_floats(100.0, 2000.0))
    fy = fx * draw(_floats(0.8, 1.25))
    cx = draw(_floats(0.0, 2000.0))
    cy = draw(_floats(0.0, 2000.0))
    s = draw(_floats(-5.0, 5.0)) if skew else 0.0
    return np.array([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@st.composite
def distortions(draw: st.DrawFn, strength: float = 1.0) -> np.ndarray:
    """Plumb-bob coefficients (k1, k2, p1, p2, k3) of realistic, invertible lenses.

    Magnitudes like calibrated webcams and machine-vision lenses; scale with
    ``strength``. Use them with normalized coordinates within about 0.6 of the axis.
    """
    k1 = draw(_floats(-0.3, 0.3)) * strength
    k2 = draw(_floats(-0.1, 0.1)) * strength
    p1 = draw(_floats(-0.005, 0.005)) * strength
    p2 = draw(_floats(-0.005, 0.005)) * strength
    k3 = draw(_floats(-0.02, 0.02)) * strength
    return np.array([k1, k2, p1, p2, k3])


@st.composite
def points_in_view(
    draw: st.DrawFn,
    n: int | None = None,
    min_depth: float = 0.5,
    max_depth: float = 50.0,
    half_angle: float = 0.6,
) -> np.ndarray:
    """(N, 3) camera-frame points in front of the camera within a cone of tan = half_angle."""
    count = n if n is not None else draw(st.integers(1, 8))
    pts = []
    for _ in range(count):
        z = draw(_floats(min_depth, max_depth))
        x = draw(_floats(-half_angle, half_angle)) * z
        y = draw(_floats(-half_angle, half_angle)) * z
        pts.append([x, y, z])
    return np.array(pts, dtype=np.float64).reshape(count, 3)


@st.composite
def marker_sightings(draw: st.DrawFn) -> dict[str, np.ndarray]:
    """A vehicle pose, a camera mount and a marker placed where that camera sees it.

    Returns the truth ``R_v_w, t_v_w`` and the inputs of the frame chain:
    ``R_c_v, t_c_v`` (camera on vehicle), ``R_t_w, t_t_w`` (marker in world) and
    ``R_t_c, t_t_c`` (marker in camera, as a detector reports it), the latter
    computed here with 4x4 homogeneous matrices, independently of any
    implementation of eqs 4.4-4.10.
    """
    yaw = draw(_floats(-np.pi, np.pi))
    small = _floats(-0.1, 0.1)
    R_v_w = Rotation.from_euler("xyz", [draw(small), draw(small), yaw]).as_matrix()
    t_v_w = np.array(
        [
            draw(_floats(-100, 100)),
            draw(_floats(-100, 100)),
            draw(_floats(0.0, 1.0)),
        ]
    )
    R_c_v = draw(rotations(include_half_turns=False))
    t_c_v = draw(translations(3.0))
    # The marker: in front of the camera, facing it (its z towards the camera) within 60 deg.
    t_t_c = draw(points_in_view(n=1, min_depth=1.0, max_depth=20.0, half_angle=0.5))[0]
    facing = Rotation.from_euler("x", np.pi)  # marker z points back at the camera
    tilt = Rotation.from_euler("xy", [draw(_floats(-1.0, 1.0)), draw(_floats(-1.0, 1.0))])
    spin = Rotation.from_euler("z", draw(_floats(-np.pi, np.pi)))
    R_t_c = (tilt * facing * spin).as_matrix()

    def h(R: np.ndarray, t: np.ndarray) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = R, t
        return m

    # world <- vehicle <- camera <- marker
    m_t_w = h(R_v_w, t_v_w) @ h(R_c_v, t_c_v) @ h(R_t_c, t_t_c)
    return {
        "R_v_w": R_v_w,
        "t_v_w": t_v_w,
        "R_c_v": R_c_v,
        "t_c_v": t_c_v,
        "R_t_c": R_t_c,
        "t_t_c": t_t_c,
        "R_t_w": m_t_w[:3, :3],
        "t_t_w": m_t_w[:3, 3],
    }
