"""Golden image sets: their generation (``python -m agvloc.simulation.data.golden``).

They are read by :mod:`agvloc.fixtures.golden_sets` (``load_set``, ``load_image``), which needs
no simulation code. Every set is a folder ``fixtures/golden/<set>/`` holding ``truth.json`` (schema
``agvloc.golden.truth``, version 1) and the frames it lists, rendered by
:mod:`agvloc.simulation.data.render` for the thesis camera (Table 7.3: 800 x 800, hfov
1.3962634 rad, pixel-centre principal point 399.5).

Noise-free frames, seeded noise at load time
--------------------------------------------
Noisy PNGs do not compress (a thesis-noise 800 x 800 RGB frame is ~1.4 MB), so
the committed frames are noise-free and each frame records ``noise.seed`` and
``noise.stddev`` (the thesis's ``N(0, 0.007)`` on the 0..1 scale, section
7.3.2). :func:`agvloc.fixtures.golden_sets.load_image` applies the noise through the one
documented function :func:`agvloc.reference.markers.synthetic.add_pixel_noise`. A few noisy frames
are committed too (``noisy/``) and :mod:`tests.test_golden` checks that loading reproduces them bit
for bit, which pins the noise function and its stream. Noise-free frames whose three channels are
equal are stored as 8-bit grey PNG (lossless; ``load_image`` expands them to RGB before adding
noise).

Ground truth of a frame
-----------------------
``camera`` (its pose ``R_cam_world, t_cam_world`` and quaternion ``q_cam_world``
(x, y, z, w)), ``markers`` (for each marker in view: ``dictionary``, ``id``,
``side_m``, ``corners_px`` (TL, TR, BR, BL of the marker frame, pixel-centre
convention), ``R_marker_cam``, ``q_marker_cam``, ``t_marker_cam``,
``distance_m``, ``view_angle_rad`` (between the marker normal and the line of
sight), ``optical_axis_angle_rad`` (the thesis's "planar angle" between the
normal and the optical axis), ``side_px`` (square root of the projected area),
``min_side_px`` (shortest projected edge), ``in_image`` (all four corners inside
the frame), ``occluded_fraction``), ``distractors`` (marker-like things that are
*not* markers: kind, and what a naive decoder reads them as), and the frame's
sweep parameters.

Command line::

    python -m agvloc.simulation.data.golden [--out DIR] [--only SET ...] [--no-manifest]

renders every set with a progress display, reports the rendering speed in
frames per second, keeps going when one frame fails (and lists it at the end,
exit status 1), and finally runs ``python -m agvloc.fixtures.manifest update --split
golden`` to rewrite the checksummed manifest.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from agvloc.fixtures.golden_sets import GOLDEN_ROOT, SCHEMA, VERSION, FrameError, load_image
from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.markers.synthetic import THESIS_PIXEL_NOISE, add_pixel_noise
from agvloc.simulation.data.render import (
    ALVAR,
    DICTIONARIES,
    CameraModel,
    MarkerQuad,
    MarkerRenderer,
    Panel,
    Scene,
    apply_illumination,
    black_square_cells,
    marker_corners_3d,
    marker_pose_in_camera,
    sheet_cells,
    thesis_camera_model,
)

__all__ = [
    "SET_NAMES",
    "SIZE_BUDGET_BYTES",
    "generate",
    "main",
    "s_path",
    "wall_panels",
]

#: The whole of ``fixtures/golden`` must stay below this (checked by the tests).
SIZE_BUDGET_BYTES = 40 * 1024 * 1024

#: Dictionaries of the sweeps: ALVAR (what the thesis ran), ArUco original (the
#: OpenCV peer's) and AprilTag 36h11 (the pupil-apriltags peer's).
SWEEP_DICTIONARIES = (ALVAR, "aruco_original", "apriltag_36h11")

#: How many frames of a set also have their noisy version committed (to pin the
#: noise function and its random stream); ~0.85 MB each, so only a few.
_PINNED_NOISY: dict[str, int] = {"sweeps_alvar": 2, "thesis_world": 1}

_R_FACING = np.diag([1.0, -1.0, -1.0])  # marker z towards a camera at the identity pose


# --------------------------------------------------------------------------- geometry helpers


def _rot(axis: Sequence[float] | NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    a = np.asarray(axis, dtype=np.float64)
    return np.asarray(cv2.Rodrigues(a / np.linalg.norm(a) * angle)[0], dtype=np.float64)


def _quat_xyzw(r: NDArray[np.float64]) -> list[float]:
    from agvloc.reference.frames import matrix_to_quaternion

    return [float(v) for v in matrix_to_quaternion(r)]


def _r(x: NDArray[np.float64], nd: int = 9) -> list[Any]:
    out: list[Any] = np.round(np.asarray(x, dtype=np.float64), nd).tolist()
    return out


def _marker_truth(
    camera: CameraModel,
    marker: MarkerQuad,
    dictionary: str,
    marker_id: int,
    R_cam_world: NDArray[np.float64],
    t_cam_world: NDArray[np.float64],
    occluded_fraction: float = 0.0,
) -> dict[str, Any] | None:
    """Ground truth of one marker, or None if part of it is behind the camera."""
    r_mc, t_mc = marker_pose_in_camera(marker, R_cam_world, t_cam_world)
    corners_cam = marker_corners_3d(marker.side) @ r_mc.T + t_mc
    if np.any(corners_cam[:, 2] <= 0.01):
        return None
    uvw = corners_cam @ camera.K.T
    uv = uvw[:, :2] / uvw[:, 2:3]
    x, y = uv[:, 0], uv[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    edges = np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)
    normal_cam = r_mc[:, 2]
    to_cam = -t_mc / np.linalg.norm(t_mc)
    view_angle = math.acos(float(np.clip(normal_cam @ to_cam, -1.0, 1.0)))
    axis_angle = math.acos(float(np.clip(-normal_cam[2], -1.0, 1.0)))
    inside = bool(
        np.all((x >= -0.5) & (x <= camera.width - 0.5) & (y >= -0.5) & (y <= camera.height - 0.5))
    )
    # the printed marker's outline (quiet zone included), projected exactly
    n = marker.cells.shape[0]
    outer_cam = marker_corners_3d(marker.side * (n + 2 * marker.quiet_zone_cells) / n)
    outer_cam = outer_cam @ r_mc.T + t_mc
    quiet_inside = False
    if np.all(outer_cam[:, 2] > 0.01):
        ouv = outer_cam @ camera.K.T
        ouv = ouv[:, :2] / ouv[:, 2:3]
        quiet_inside = bool(
            np.all((ouv >= -0.5) & (ouv <= np.array([camera.width, camera.height]) - 0.5))
        )
    return {
        "dictionary": dictionary,
        "id": int(marker_id),
        "side_m": float(marker.side),
        "corners_px": _r(uv, 6),
        "R_marker_cam": _r(r_mc),
        "q_marker_cam": _r(np.array(_quat_xyzw(r_mc))),
        "t_marker_cam": _r(t_mc),
        "distance_m": round(float(np.linalg.norm(t_mc)), 9),
        "view_angle_rad": round(view_angle, 9),
        "optical_axis_angle_rad": round(axis_angle, 9),
        "facing_camera": bool(normal_cam @ to_cam > 0),
        "side_px": round(math.sqrt(area), 6),
        "min_side_px": round(float(edges.min()), 6),
        "in_image": inside,
        "quiet_zone_in_image": quiet_inside,
        "occluded_fraction": round(float(occluded_fraction), 6),
    }


def _camera_truth(
    R_cam_world: NDArray[np.float64], t_cam_world: NDArray[np.float64], name: str = "camera"
) -> dict[str, Any]:
    return {
        "name": name,
        "R_cam_world": _r(R_cam_world),
        "q_cam_world": _r(np.array(_quat_xyzw(R_cam_world))),
        "t_cam_world": _r(t_cam_world),
    }


# --------------------------------------------------------------------------- frame specs


@dataclass
class FrameSpec:
    """Everything needed to render one frame and write its ground truth."""

    scene: Scene
    R_cam_world: NDArray[np.float64]
    t_cam_world: NDArray[np.float64]
    truth_markers: list[tuple[int, str, int, float]]  # (scene index, dictionary, id, occluded)
    params: dict[str, Any]
    sweep: str
    noise_stddev: float = THESIS_PIXEL_NOISE
    distractors: list[dict[str, Any]] = field(default_factory=list)
    lighting: dict[str, Any] | None = None
    blur_poses: list[tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None
    share_image_with: int | None = None  # index of an earlier frame with the same image
    camera_name: str = "camera"
    visibility_from_labels: bool = False


def _placed_marker(
    camera: CameraModel,
    cells: NDArray[np.uint8],
    distance: float,
    view_angle: float,
    roll: float,
    rng: np.random.Generator,
    side: float = 1.0,
    tilt_axis_angle: float | None = None,
    centre_px: tuple[float, float] | None = None,
) -> MarkerQuad:
    """A marker at ``distance`` along a ray through a (seeded) image point, turned by
    ``view_angle`` away from the line of sight about a random in-plane axis, then
    rolled by ``roll`` about its normal. The camera is at the identity pose.

    The image point is drawn (up to 200 tries, shrinking the offset) so that the
    whole printed marker, quiet zone included, is inside the frame; a marker too
    big to fit is centred."""
    n = cells.shape[0]
    for attempt in range(200):
        if centre_px is not None:
            pick = centre_px
        else:
            spread = 220.0 * (1.0 - attempt / 200.0)
            du, dv = rng.uniform(-1.0, 1.0, 2) * spread
            pick = (camera.cx + du, camera.cy + dv)
        m = _oriented_marker(
            camera, cells, distance, view_angle, roll, rng, side, tilt_axis_angle, pick
        )
        if centre_px is not None or _quiet_zone_inside(camera, m, n):
            return m
    return _oriented_marker(
        camera,
        cells,
        distance,
        view_angle,
        roll,
        rng,
        side,
        tilt_axis_angle,
        (camera.cx, camera.cy),
    )


def _quiet_zone_inside(camera: CameraModel, m: MarkerQuad, n: int) -> bool:
    scale = (n + 2 * m.quiet_zone_cells) / n
    outer = marker_corners_3d(m.side * scale) @ m.R_marker_world.T + m.t_marker_world
    if np.any(outer[:, 2] <= 0):
        return False
    uv = outer @ camera.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    return bool(np.all((uv >= 1.0) & (uv <= np.array([camera.width, camera.height]) - 2.0)))


def _oriented_marker(
    camera: CameraModel,
    cells: NDArray[np.uint8],
    distance: float,
    view_angle: float,
    roll: float,
    rng: np.random.Generator,
    side: float,
    tilt_axis_angle: float | None,
    centre_px: tuple[float, float],
) -> MarkerQuad:
    ray = np.linalg.solve(camera.K, np.array([centre_px[0], centre_px[1], 1.0]))
    ray = ray / np.linalg.norm(ray)
    t = ray * distance
    # frame facing the camera along the ray: z = -ray, y up-ish
    z = -ray
    x = np.cross(np.array([0.0, -1.0, 0.0]), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    r_face = np.column_stack([x, y, z])
    phi = rng.uniform(0, 2 * np.pi) if tilt_axis_angle is None else tilt_axis_angle
    axis = np.array([math.cos(phi), math.sin(phi), 0.0])
    r = r_face @ _rot(axis, view_angle) if view_angle else r_face
    r = r @ _rot([0, 0, 1], roll) if roll else r
    return MarkerQuad(cells, side, r, t)


class _Sweep:
    """The frames of one dictionary's sweeps as they are built: the camera, the one seeded
    generator every sweep draws from in turn (the order of the draws fixes the committed
    frames), and the spec list. One marker per frame, the camera at the identity pose."""

    def __init__(self, dictionary: str, seed: int) -> None:
        from agvloc.reference.markers.dictionaries import get_dictionary

        self.dictionary = dictionary
        self.cam = thesis_camera_model()
        self.rng = np.random.default_rng(seed)
        self.n_ids = DICTIONARIES[dictionary]
        # ids whose rotations read alike (ARUCO_ORIGINAL's 1023) have no defined first
        # corner: no corner order or pose can be checked on them, so sweeps skip them
        self.ambiguous = get_dictionary(dictionary).orientation_ambiguous_ids
        self.specs: list[FrameSpec] = []

    def cells(self) -> tuple[NDArray[np.uint8], int]:
        """A random id of the dictionary (not an ambiguous one) and its cells."""
        mid = int(self.rng.integers(self.n_ids))
        while mid in self.ambiguous:
            mid = int(self.rng.integers(self.n_ids))
        return sheet_cells(self.dictionary, mid), mid

    def roll(self) -> float:
        return float(self.rng.uniform(-np.pi, np.pi))

    def add(
        self, marker: MarkerQuad, mid: int, sweep: str, params: dict[str, Any], **kw: Any
    ) -> None:
        panels = kw.pop("panels", [])
        occluded = kw.pop("occluded", 0.0)
        truth = [(0, self.dictionary, mid, occluded)]
        self.specs.append(
            FrameSpec(Scene([marker], panels), np.eye(3), np.zeros(3), truth, params, sweep, **kw)
        )


def _distance_sweep(b: _Sweep) -> None:
    """Distance 1..25 m, frontal (thesis world: markers 1 m, up to the 20 m gate)."""
    for dist in range(1, 26):
        c, mid = b.cells()
        m = _placed_marker(b.cam, c, float(dist), 0.0, b.roll(), b.rng)
        b.add(m, mid, "distance", {"distance_m": dist})


def _view_angle_sweep(b: _Sweep) -> None:
    """View angle 0..80 degrees at 3 m and 8 m."""
    for d in (3.0, 8.0):
        for deg in range(0, 81, 10):
            c, mid = b.cells()
            m = _placed_marker(b.cam, c, d, math.radians(deg), b.roll(), b.rng)
            b.add(m, mid, "view_angle", {"distance_m": d, "view_angle_deg": deg})


def _rotation_sweep(b: _Sweep) -> None:
    """In-plane rotation 0..345 degrees, 4 m, 20 degrees off-axis."""
    for deg in range(0, 360, 15):
        c, mid = b.cells()
        m = _placed_marker(
            b.cam, c, 4.0, math.radians(20), math.radians(deg), b.rng, tilt_axis_angle=0.0
        )
        b.add(m, mid, "rotation", {"roll_deg": deg, "view_angle_deg": 20})


def _size_angle_sweep(b: _Sweep) -> None:
    """Marker size in pixels x view angle (the false negative rate, the minimal size)."""
    for size_px in (7, 8, 10, 12, 14, 16, 18, 20, 24, 30, 40, 60):
        for deg in (0, 20, 40, 60, 70):
            c, mid = b.cells()
            d = b.cam.fx * 1.0 / size_px
            m = _placed_marker(b.cam, c, d, math.radians(deg), b.roll(), b.rng)
            params = {"frontal_side_px": size_px, "view_angle_deg": deg, "distance_m": round(d, 6)}
            b.add(m, mid, "size_angle", params)


#: The lighting sweep's conditions (:func:`agvloc.simulation.data.render.apply_illumination`):
#: dim, veiled (low contrast), uneven, shadow edge.
_LIGHTS: tuple[dict[str, Any], ...] = (
    {"gain": 0.5},
    {"gain": 0.25},
    {"gain": 0.12},
    {"gain": 0.06},
    {"gain": 0.4, "offset": 0.3},
    {"gain": 0.25, "offset": 0.5},
    {"gain": 0.15, "offset": 0.7},
    {"gain": 0.6, "gradient": [0.9, 0.0]},
    {"gain": 0.6, "gradient": [0.0, -0.9]},
    {"gain": 1.0, "vignette": 0.9},
    {"gain": 1.0, "shadow": [1.0, 0.0, 399.5, 0.25]},
    {"gain": 0.8, "shadow": [0.7071, 0.7071, 565.0, 0.15]},
)


def _lighting_sweep(b: _Sweep) -> None:
    """One marker at 4 m, 25 degrees, in the image centre, per lighting condition."""
    for light in _LIGHTS:
        c, mid = b.cells()
        m = _placed_marker(
            b.cam, c, 4.0, math.radians(25), b.roll(), b.rng, centre_px=(399.5, 399.5)
        )
        b.add(m, mid, "lighting", dict(light), lighting=light)


def _noise_sweep(b: _Sweep) -> None:
    """One image at several noise levels (section 7.3.2's 0.007 among them): the frames
    after the first share its image."""
    c, mid = b.cells()
    m_noise = _placed_marker(b.cam, c, 8.0, math.radians(30), b.roll(), b.rng)
    first = len(b.specs)
    for k, std in enumerate((0.0, 0.007, 0.014, 0.028, 0.056, 0.1)):
        share = None if k == 0 else first
        b.add(
            m_noise, mid, "noise", {"noise_stddev": std}, noise_stddev=std, share_image_with=share
        )


def _occlusion_sweep(b: _Sweep) -> None:
    """Partial occlusion: an occluder 1 cm in front of the marker, over an edge, a corner
    or the centre."""
    for kind in ("edge", "corner", "centre"):
        for frac in (0.05, 0.1, 0.2, 0.3, 0.5):
            c, mid = b.cells()
            m = _placed_marker(b.cam, c, 4.0, math.radians(15), 0.0, b.rng)
            panel, covered = _occluder(m, kind, frac, b.rng)
            b.add(
                m,
                mid,
                "occlusion",
                {"kind": kind, "fraction": frac},
                panels=[panel],
                occluded=covered,
            )


def _motion_blur_sweep(b: _Sweep) -> None:
    """Motion blur: a pan or a tilt during the exposure, 9 sub-frames."""
    for axis_name, axis in (("pan", (0.0, 1.0, 0.0)), ("tilt", (1.0, 0.0, 0.0))):
        for blur_px in (1, 2, 4, 8, 16):
            c, mid = b.cells()
            m = _placed_marker(b.cam, c, 4.0, math.radians(10), b.roll(), b.rng)
            half = blur_px / b.cam.fx / 2.0
            poses = [(_rot(axis, a), np.zeros(3)) for a in np.linspace(-half, half, 9)]
            params = {"motion": axis_name, "blur_px": blur_px}
            b.add(m, mid, "motion_blur", params, blur_poses=poses)


def _sweep_specs(dictionary: str, seed: int) -> list[FrameSpec]:
    """The sweeps of one dictionary, in this order (each draws from the same generator)."""
    b = _Sweep(dictionary, seed)
    for sweep in (
        _distance_sweep,
        _view_angle_sweep,
        _rotation_sweep,
        _size_angle_sweep,
        _lighting_sweep,
        _noise_sweep,
        _occlusion_sweep,
        _motion_blur_sweep,
    ):
        sweep(b)
    return b.specs


def _occluder(
    marker: MarkerQuad, kind: str, fraction: float, rng: np.random.Generator
) -> tuple[Panel, float]:
    """A grey panel 1 cm in front of the marker covering ``fraction`` of its black square.

    The covered fraction is computed in the marker plane (the 1 cm offset's
    parallax is below 0.01 px at these distances)."""
    e = marker.side
    if kind == "edge":  # a band along the bottom edge
        w, h = e * 1.4, fraction * e
        cx, cy = 0.0, -e / 2 + h / 2
        covered_w, covered_h = e, h
    elif kind == "corner":  # a square over the bottom-right corner
        s = math.sqrt(fraction) * e
        w = h = s
        cx, cy = e / 2 - s / 2, -e / 2 + s / 2
        covered_w, covered_h = s, s
    elif kind == "centre":
        s = math.sqrt(fraction) * e
        w = h = s
        cx, cy = 0.0, 0.0
        covered_w, covered_h = s, s
    else:
        raise InvalidArgumentError("kind", f"unknown occluder kind {kind!r}")
    centre = marker.R_marker_world @ np.array([cx, cy, 0.01]) + marker.t_marker_world
    shade = float(rng.uniform(0.2, 0.7))
    panel = Panel(
        w, h, marker.R_marker_world, centre, color=(shade, shade, shade), label="occluder"
    )
    return panel, covered_w * covered_h / (e * e)


def _clutter_texture(rng: np.random.Generator, size: int = 512) -> NDArray[np.uint8]:
    """Seeded clutter: filled and outlined rectangles (some square, marker-like),
    lines, circles and a checkerboard patch, in grey and colour."""
    img = np.full((size, size, 3), int(rng.integers(90, 200)), np.uint8)
    for _ in range(int(rng.integers(25, 45))):
        kind = int(rng.integers(5))
        color = tuple(int(v) for v in rng.integers(0, 256, 3))
        if rng.random() < 0.5:
            g = int(rng.integers(0, 256))
            color = (g, g, g)
        p = rng.integers(0, size, 2)
        q = p + rng.integers(10, size // 3, 2)
        if kind == 0:
            cv2.rectangle(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), color, -1)
        elif kind == 1:
            s = int(rng.integers(15, 90))
            cv2.rectangle(
                img,
                (int(p[0]), int(p[1])),
                (int(p[0]) + s, int(p[1]) + s),
                color,
                int(rng.integers(2, 12)),
            )
        elif kind == 2:
            cv2.line(
                img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), color, int(rng.integers(1, 8))
            )
        elif kind == 3:
            cv2.circle(img, (int(p[0]), int(p[1])), int(rng.integers(5, 60)), color, -1)
        else:
            n = int(rng.integers(3, 8))
            cs = int(rng.integers(6, 20))
            for i in range(n):
                for j in range(n):
                    if (i + j) % 2 == 0:
                        x0, y0 = int(p[0]) + i * cs, int(p[1]) + j * cs
                        cv2.rectangle(img, (x0, y0), (x0 + cs - 1, y0 + cs - 1), (0, 0, 0), -1)
    return img


def _exact_twin(dictionary: str, cells: NDArray[np.uint8]) -> int | None:
    """The id of ``dictionary`` whose cells equal ``cells`` in some rotation, else None.

    A mirrored ALVAR marker always has one (``codec.mirror_id``); a mirrored
    ARUCO_ORIGINAL id 12 is, cell for cell, id 192: no detector can tell them
    apart without a list of installed ids."""
    for mid in range(DICTIONARIES.get(dictionary, 0)):
        ref = sheet_cells(dictionary, mid)
        if any(np.array_equal(np.rot90(ref, o), cells) for o in range(4)):
            return mid
    return None


class _Negatives:
    """The negative frames as they are built: the camera, the one seeded generator every
    group draws from in turn (the order of the draws fixes the committed frames), the
    spec list. The camera is at the identity pose."""

    def __init__(self, seed: int) -> None:
        self.cam = thesis_camera_model()
        self.rng = np.random.default_rng(seed)
        self.specs: list[FrameSpec] = []

    def add(
        self,
        scene: Scene,
        kind: str,
        params: dict[str, Any],
        distractors: list[dict[str, Any]],
        truth: list[tuple[int, str, int, float]] | None = None,
    ) -> None:
        self.specs.append(
            FrameSpec(
                scene, np.eye(3), np.zeros(3), truth or [], params, kind, distractors=distractors
            )
        )

    def random_pose_marker(
        self, cells: NDArray[np.uint8], d: float, max_angle: float
    ) -> MarkerQuad:
        """``cells`` at ``d`` m, a random view angle up to ``max_angle`` and roll."""
        view = float(self.rng.uniform(0, max_angle))
        roll = float(self.rng.uniform(-np.pi, np.pi))
        return _placed_marker(self.cam, cells, d, view, roll, self.rng)


def _empty_frames(b: _Negatives) -> None:
    """Background only, and grey walls of a corridor with a floor."""
    b.add(Scene([], [], background=0.5), "empty", {"what": "uniform background"}, [])
    for k in range(3):
        shade = float(b.rng.uniform(0.3, 0.8))
        tilt = _rot([0, 1, 0], float(b.rng.uniform(-0.8, 0.8)))
        depth = float(b.rng.uniform(4, 12))
        wall = Panel(20.0, 12.0, _R_FACING @ tilt, np.array([0.0, 0.0, depth]), color=(shade,) * 3)
        floor = Panel(
            40.0,
            40.0,
            _rot([1, 0, 0], -np.pi / 2),
            np.array([0.0, 2.5, 10.0]),
            color=(0.3, 0.3, 0.3),
        )
        b.add(Scene([], [wall, floor], background=0.7), "empty", {"what": "walls", "k": k}, [])


def _clutter_frames(b: _Negatives) -> None:
    """Clutter walls, seen at several angles and distances."""
    for k in range(12):
        tex = _clutter_texture(b.rng)
        r = (
            _R_FACING
            @ _rot([0, 1, 0], float(b.rng.uniform(-0.7, 0.7)))
            @ _rot([1, 0, 0], float(b.rng.uniform(-0.4, 0.4)))
        )
        d = float(b.rng.uniform(1.5, 6.0))
        panel = Panel(3.0, 3.0, r, np.array([0.0, 0.0, d]), texture=tex)
        background = float(b.rng.uniform(0.2, 0.8))
        b.add(
            Scene([], [panel], background=background),
            "clutter",
            {"k": k, "distance_m": round(d, 3)},
            [],
        )


def _distractor_cells() -> list[tuple[str, NDArray[np.uint8], dict[str, Any]]]:
    """Marker-like things that are not markers, with what a decoder reads them as: black
    frames, an all-black square, mirrored markers (an ALVAR mirror *is* another id)."""
    from agvloc.reference.markers.codec import MIRROR_SAFE_IDS, mirror_id

    out: list[tuple[str, NDArray[np.uint8], dict[str, Any]]] = []
    for n, border in ((9, 2), (7, 1), (8, 1)):
        info = {
            "kind": "black frame, white inside",
            "cells": n,
            "border": border,
            "alvar_reads_as": 0 if n == 9 else None,
        }
        out.append(("white_inside", black_square_cells(n, "white", border), info))
    info = {"kind": "all-black square", "cells": 9, "alvar_reads_as": 255}
    out.append(("all_black", black_square_cells(9, "black"), info))
    safe = [i for i in MIRROR_SAFE_IDS if mirror_id(i) != i]
    for i in (safe[3], safe[40]):
        info = {"kind": "mirrored marker", "dictionary": ALVAR, "id": i, "reads_as": mirror_id(i)}
        out.append(("mirrored", sheet_cells(ALVAR, i, mirrored=True), info))
    for dct, i in (("aruco_original", 12), ("apriltag_36h11", 5)):
        cells = sheet_cells(dct, i, mirrored=True)
        info = {
            "kind": "mirrored marker",
            "dictionary": dct,
            "id": i,
            "reads_as": _exact_twin(dct, cells),
        }
        out.append(("mirrored", sheet_cells(dct, i, mirrored=True), info))
    return out


def _distractor_frames(b: _Negatives) -> None:
    """Each distractor at three random poses, 2-6 m."""
    for label, cells, info in _distractor_cells():
        for _ in range(3):
            d = float(b.rng.uniform(2.0, 6.0))
            m = b.random_pose_marker(cells, d, 0.8)
            b.add(
                Scene([m]),
                "distractor",
                {"distractor": label, "distance_m": round(d, 3)},
                [dict(info)],
            )


def _other_dictionary_frames(b: _Negatives) -> None:
    """A marker of another dictionary: a positive for its own, a negative for the others."""
    for dct in ("alvar", "aruco_original", "apriltag_36h11", "DICT_4X4_50", "DICT_6X6_250"):
        name = dct.lower().removeprefix("dict_")
        for _ in range(2):
            mid = int(b.rng.integers(50))
            d = float(b.rng.uniform(2.0, 6.0))
            m = b.random_pose_marker(sheet_cells(name, mid), d, 0.7)
            b.add(
                Scene([m]),
                "other_dictionary",
                {"dictionary": name, "distance_m": round(d, 3)},
                [],
                truth=[(0, name, mid, 0.0)],
            )


def _negative_specs(seed: int) -> list[FrameSpec]:
    """The negatives, in this order (each group draws from the same generator)."""
    b = _Negatives(seed)
    for group in (_empty_frames, _clutter_frames, _distractor_frames, _other_dictionary_frames):
        group(b)
    return b.specs


def _library_specs(dictionary: str) -> list[FrameSpec]:
    """Every id of the dictionary, 49 to a frame (7 x 7 grid, frontal, 2.5 m):
    measures library size and inter-marker confusion."""
    n_ids = DICTIONARIES[dictionary]
    per = 49
    side = 0.32
    pitch = 0.5
    specs: list[FrameSpec] = []
    for start in range(0, n_ids, per):
        ids = list(range(start, min(n_ids, start + per)))
        markers = []
        truth = []
        for k, mid in enumerate(ids):
            i, j = divmod(k, 7)
            t = np.array([(j - 3) * pitch, (i - 3) * pitch, 2.5])
            r = _R_FACING @ _rot([0, 0, 1], math.radians(7 + 11 * (k % 5)))
            markers.append(MarkerQuad(sheet_cells(dictionary, mid), side, r, t))
            truth.append((k, dictionary, mid, 0.0))
        specs.append(
            FrameSpec(
                Scene(markers, [], background=1.0),
                np.eye(3),
                np.zeros(3),
                truth,
                {"ids": [ids[0], ids[-1]]},
                "library",
            )
        )
    return specs


# --------------------------------------------------------------------------- thesis world

#: Walls of the potrooms and corridor (section 7.2.1, Fig. 7.13 is missing from the
#: text): planes placed 2 cm behind the markers of Tables A.5-A.6, spans chosen so
#: that every marker has a wall behind it and the chapter-8 S path stays free.
#: (axis, coordinate, low, high, normal sign)
_WALLS: tuple[tuple[str, float, float, float, float], ...] = (
    ("y", 0.48, 40.0, 100.22, +1),  # potroom 1, south (tags 5-7)
    ("y", 24.02, 40.0, 91.0, -1),  # potroom 1, north (tags 12, 14)
    ("x", 100.22, 0.48, 95.0, -1),  # potroom 1 east end and corridor east (0-4, 8-10, 16, 23)
    ("x", 90.98, 24.02, 100.02, +1),  # corridor west (13, 15, 20-22, 24)
    ("y", 100.02, 90.98, 100.22, -1),  # corridor north end (11)
    ("y", 85.18, 100.22, 130.0, +1),  # potroom 2 south (29)
    ("y", 109.02, 100.22, 130.0, -1),  # potroom 2 north (26-28)
    ("x", 40.0, 0.48, 24.02, +1),  # potroom 1 west end
)


def wall_panels() -> list[Panel]:
    """The potroom walls behind the markers (:data:`_WALLS`), grey panels 8 m high: the
    backdrop of the golden sets and of the chapter-8 indoor renders. Not from the thesis,
    whose Fig. 7.13 is missing: placed 2 cm behind the markers of Tables A.5-A.6."""
    panels = []
    height = 8.0
    for axis, c, lo, hi, sign in _WALLS:
        mid = (lo + hi) / 2
        length = hi - lo
        if axis == "y":  # plane y = c, normal (0, sign, 0); x along the wall
            z_axis = np.array([0.0, sign, 0.0])
            centre = np.array([mid, c, height / 2])
        else:
            z_axis = np.array([sign, 0.0, 0.0])
            centre = np.array([c, mid, height / 2])
        # panel x along the wall, y up (world z), z the wall's normal: proper rotation
        up = np.array([0.0, 0.0, 1.0])
        r = np.column_stack([np.cross(up, z_axis), up, z_axis])
        panels.append(Panel(length, height, r, centre, color=(0.62, 0.62, 0.62), label="wall"))
    # lintel over the corridor entrance (tag 18 hangs there at 4.5 m)
    r = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    panels.append(
        Panel(9.24, 4.0, r, np.array([95.6, 24.02, 6.0]), color=(0.62,) * 3, label="lintel")
    )
    floor_r = np.eye(3)
    panels.append(
        Panel(200.0, 200.0, floor_r, np.array([80.0, 50.0, 0.0]), color=(0.35,) * 3, label="floor")
    )
    return panels


def s_path(step_m: float = 4.0) -> list[tuple[float, float, float]]:
    """Vehicle poses ``(x, y, yaw)`` along the chapter-8 S path (section 8.1.2, eq 8.2).

    The thesis gives the start (70, 13, yaw 0), the end (103, 100, yaw 0), a
    left turn into the corridor and a right turn out of it (the path itself is
    not printed). Here: straight along y = 13, a left quarter circle of radius
    8 m onto the corridor centre line x = 95.6 (midway between the walls at
    x = 91 and x = 100.2 of Table A.6), straight north, and a right quarter
    circle of radius 7.4 m ending at (103, 100) heading +x. Sampled every
    ``step_m`` metres of arc length, end point included.
    """
    step = float(step_m)
    if not step > 0:
        raise InvalidArgumentError("step_m", "must be positive")
    xc, r1, r2 = 95.6, 8.0, 7.4
    y_turn2 = 100.0 - r2
    segs: list[tuple[str, float]] = [
        ("line1", xc - r1 - 70.0),
        ("arc1", math.pi / 2 * r1),
        ("line2", y_turn2 - (13.0 + r1)),
        ("arc2", math.pi / 2 * r2),
    ]
    total = sum(length for _, length in segs)
    poses = []
    s_values = [*np.arange(0.0, total, step).tolist(), total]
    for s in s_values:
        rest = s
        name = segs[-1][0]
        for name, length in segs:  # noqa: B007 - the segment the loop stops in is used
            if rest <= length + 1e-9:
                break
            rest -= length
        if name == "line1":
            poses.append((70.0 + rest, 13.0, 0.0))
        elif name == "arc1":
            a = rest / r1
            poses.append((xc - r1 + r1 * math.sin(a), 13.0 + r1 - r1 * math.cos(a), a))
        elif name == "line2":
            poses.append((xc, 13.0 + r1 + rest, math.pi / 2))
        else:
            a = rest / r2
            poses.append((xc + r2 - r2 * math.cos(a), y_turn2 + r2 * math.sin(a), math.pi / 2 - a))
    return poses


def _thesis_world_specs() -> list[FrameSpec]:
    from agvloc.fixtures.thesis import camera_rig, marker_map, scenarios

    mmap = marker_map()
    seen_poses: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    markers: list[MarkerQuad] = []
    ids: list[int] = []
    skipped: list[int] = []
    for mid in sorted(mmap):
        mp = mmap[mid]
        if any(np.allclose(mp.t_t_w, t) and np.allclose(mp.R_t_w, r) for r, t in seen_poses):
            skipped.append(mid)  # tag 17 duplicates tag 15's pose (Table A.6)
            continue
        seen_poses.append((mp.R_t_w, mp.t_t_w))
        markers.append(MarkerQuad(sheet_cells(ALVAR, mid), mp.size, mp.R_t_w, mp.t_t_w))
        ids.append(mid)
    scene = Scene(markers, wall_panels(), background=0.8)
    rig = camera_rig()
    sc = scenarios()
    stationary = sc["indoor_stationary"]
    vehicle_poses = [
        (
            "stationary",
            float(stationary.start_position[0]),
            float(stationary.start_position[1]),
            float(stationary.start_orientation[2]),
        )
    ]
    vehicle_poses += [("s_path", x, y, yaw) for x, y, yaw in s_path()]
    z_v = float(stationary.start_position[2])
    specs = []
    for k, (label, x, y, yaw) in enumerate(vehicle_poses):
        r_v = _rot([0, 0, 1], yaw) if yaw else np.eye(3)
        t_v = np.array([x, y, z_v])
        for cam_name in ("right", "front", "left"):
            mount = rig[cam_name]
            r_cw = r_v @ mount.R_c_v
            t_cw = r_v @ mount.t_c_v + t_v
            truth = [(i, ALVAR, mid, 0.0) for i, mid in enumerate(ids)]
            specs.append(
                FrameSpec(
                    scene,
                    r_cw,
                    t_cw,
                    truth,
                    {
                        "scenario": "indoor_stationary"
                        if label == "stationary"
                        else "indoor_moving",
                        "pose_index": k,
                        "vehicle_x_m": round(x, 6),
                        "vehicle_y_m": round(y, 6),
                        "vehicle_z_m": z_v,
                        "vehicle_yaw_rad": round(yaw, 9),
                        "camera": cam_name,
                        "not_rendered_ids": skipped,
                    },
                    label,
                    camera_name=cam_name,
                    visibility_from_labels=True,
                )
            )
    return specs


# --------------------------------------------------------------------------- sets

_SETS: dict[str, tuple[str, Callable[[], list[FrameSpec]]]] = {}


def _register() -> None:
    for k, dct in enumerate(SWEEP_DICTIONARIES):
        _SETS[f"sweeps_{dct}"] = (
            f"Sweeps for {dct}: distance 1-25 m, view angle 0-80 deg, in-plane rotation, "
            "marker size in pixels x view angle, lighting, noise level, occlusion, motion blur.",
            lambda dct=dct, k=k: _sweep_specs(dct, 1000 + k),  # type: ignore[misc]
        )
    _SETS["negatives"] = (
        "Negatives: empty frames, clutter, marker-like distractors (black frame with white "
        "inside, all-black square, mirrored markers) and markers of other dictionaries.",
        lambda: _negative_specs(2000),
    )
    for dct in SWEEP_DICTIONARIES:
        _SETS[f"library_{dct}"] = (
            f"Every id of {dct}, 49 per frame, frontal at 2.5 m: library size and confusion.",
            lambda dct=dct: _library_specs(dct),  # type: ignore[misc]
        )
    _SETS["thesis_world"] = (
        "The thesis world: the three cameras of Table 7.4 on the vehicle at the chapter-8 "
        "poses (stationary, eq 8.1; S path, eq 8.2) seeing the marker map of Tables A.5-A.6.",
        _thesis_world_specs,
    )


_register()
#: Names of every golden set, in generation order.
SET_NAMES: tuple[str, ...] = tuple(_SETS)


def _noise_seed(set_name: str, index: int) -> int:
    digest = hashlib.sha256(f"{set_name}/{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def _write_png(path: Path, image: NDArray[np.uint8]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if (
        image.ndim == 3
        and np.array_equal(image[..., 0], image[..., 1])
        and np.array_equal(image[..., 0], image[..., 2])
    ):
        data: NDArray[Any] = image[..., 0]
    elif image.ndim == 3:
        data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    else:
        data = image
    ok, buf = cv2.imencode(".png", data, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise OSError(f"PNG encoding failed for {path}")
    path.write_bytes(buf.tobytes())


def _render_frame(renderer: MarkerRenderer, spec: FrameSpec) -> NDArray[np.uint8]:
    if spec.blur_poses:
        img = renderer.render_motion_blur(spec.scene, spec.blur_poses)
    else:
        img = renderer.render(spec.scene, spec.R_cam_world, spec.t_cam_world)
    if spec.lighting:
        kw = dict(spec.lighting)
        for key in ("gradient", "shadow"):
            if key in kw:
                kw[key] = tuple(kw[key])
        img = apply_illumination(img, **kw)
    return img


def _frame_truth(
    renderer: MarkerRenderer, spec: FrameSpec, index: int, set_name: str
) -> dict[str, Any]:
    cam = renderer.camera
    labels = free = None
    if spec.visibility_from_labels:
        # the same rasterisation with and without the walls: the ratio of label
        # pixels is the fraction of the marker (with its quiet zone) walls hide
        labels = renderer.render_labels(spec.scene, spec.R_cam_world, spec.t_cam_world)
        free = renderer.render_labels(Scene(spec.scene.markers), spec.R_cam_world, spec.t_cam_world)
    markers = []
    for scene_index, dct, mid, occluded in spec.truth_markers:
        m = spec.scene.markers[scene_index]
        t = _marker_truth(cam, m, dct, mid, spec.R_cam_world, spec.t_cam_world, occluded)
        if t is None:
            continue
        if labels is not None and free is not None:
            if not t["facing_camera"]:
                continue
            visible = int(np.count_nonzero(labels == scene_index))
            if visible == 0:
                continue
            unoccluded = max(int(np.count_nonzero(free == scene_index)), 1)
            t["occluded_fraction"] = round(max(0.0, 1.0 - visible / unoccluded), 6)
        markers.append(t)
    seed = _noise_seed(set_name, index)
    return {
        "index": index,
        "sweep": spec.sweep,
        "params": spec.params,
        "camera": _camera_truth(spec.R_cam_world, spec.t_cam_world, spec.camera_name),
        "noise": {"stddev": spec.noise_stddev, "seed": seed},
        "lighting": spec.lighting,
        "blur_subframes": len(spec.blur_poses) if spec.blur_poses else None,
        "markers": markers,
        "distractors": spec.distractors,
    }


class _Progress:
    """One-line progress display on stderr: set, count, frames per second, ETA."""

    def __init__(self, name: str, total: int) -> None:
        self.name, self.total, self.start, self.done = name, total, time.perf_counter(), 0
        self.render_s = 0.0
        self.rendered = 0

    def step(self, render_s: float) -> None:
        self.done += 1
        self.render_s += render_s
        self.rendered += 1 if render_s > 0 else 0
        # redraw every frame on a terminal, every ~10 % otherwise (CI logs)
        every = 1 if sys.stderr.isatty() else max(1, self.total // 10)
        if self.done % every and self.done != self.total:
            return
        el = time.perf_counter() - self.start
        fps = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / fps if fps > 0 else 0.0
        bar = "#" * int(30 * self.done / max(self.total, 1))
        end = "\r" if sys.stderr.isatty() else "\n"
        sys.stderr.write(
            f"{end}{self.name:<24} [{bar:<30}] {self.done}/{self.total} {fps:6.1f} frames/s "
            f"ETA {eta:5.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> dict[str, float]:
        el = time.perf_counter() - self.start
        sys.stderr.write("\n")
        return {
            "frames": self.done,
            "seconds": el,
            "frames_per_s": self.done / el if el > 0 else 0.0,
            # rendering alone (lighting and blur included; no truth, no PNG)
            "render_frames_per_s": self.rendered / self.render_s if self.render_s > 0 else 0.0,
        }


def _frame_image(
    r: MarkerRenderer, spec: FrameSpec, i: int, folder: Path, images: dict[int, str]
) -> tuple[NDArray[np.uint8], str, float]:
    """Frame ``i``'s noise-free image, its path relative to ``folder`` and the rendering
    time: an earlier frame's (``share_image_with``) read back, else rendered and written."""
    if spec.share_image_with is not None and spec.share_image_with in images:
        rel = images[spec.share_image_with]
        return load_image(folder / rel, noisy=False), rel, 0.0
    t0 = time.perf_counter()
    img = _render_frame(r, spec)
    render_s = time.perf_counter() - t0
    rel = f"frames/{i:04d}.png"
    _write_png(folder / rel, img)
    return img, rel, render_s


def _write_noisy(
    entry: dict[str, Any], img: NDArray[np.uint8], spec: FrameSpec, i: int, folder: Path
) -> None:
    """Commit the frame's noisy version too (``noisy/``), pinning the noise function and
    its random stream (:data:`_PINNED_NOISY`)."""
    noisy = add_pixel_noise(img, spec.noise_stddev, rng=entry["noise"]["seed"])
    nrel = f"noisy/{i:04d}.png"
    _write_png(folder / nrel, noisy)
    entry["noisy_image"] = nrel


def _truth_document(
    set_name: str,
    description: str,
    camera: dict[str, Any],
    errors: Sequence[FrameError],
    frames: list[dict[str, Any]],
) -> dict[str, Any]:
    """A set's ``truth.json``: its provenance, conventions, failed frames and frames."""
    return {
        "schema": SCHEMA,
        "version": VERSION,
        "set": set_name,
        "description": description,
        "generator": "python -m agvloc.simulation.data.golden",
        "camera": camera,
        "camera_source": "thesis Table 7.3 (800 x 800, hfov 1.3962634 rad, 8-bit RGB); "
        "f = width / (2 tan(hfov/2)); pixel-centre principal point",
        "noise": {
            "function": (
                "agvloc.reference.markers.synthetic.add_pixel_noise(image, stddev, rng=seed)"
            ),
            "model": "AWGN N(0, stddev) on 0..1 per pixel and channel, clipped, rounded "
            "(thesis section 7.3.2, Table 7.3: stddev 0.007)",
        },
        "conventions": {
            "pixels": "pixel-centre: the centre of the top-left pixel is (0, 0)",
            "corners": "TL, TR, BR, BL of the marker frame: (-e/2,+e/2), (+e/2,+e/2), "
            "(+e/2,-e/2), (-e/2,-e/2)",
            "marker_frame": "x right, y up, z out of the marker towards the viewer (ALVAR)",
            "camera_frame": "optical: z forward, x right, y down",
            "poses": "R_a_b, t_a_b map frame a to frame b: p_b = R_a_b p_a + t_a_b",
            "quaternions": "(x, y, z, w)",
            "dictionaries": "names of agvloc.reference.markers.dictionaries; apriltag_36h11 "
            "drawn as OpenCV 5 draws it (the AprilTag library's tag turned 180 degrees)",
        },
        "errors": [e.__dict__ for e in errors],
        "frames": frames,
    }


def generate(
    set_name: str,
    out: Path = GOLDEN_ROOT,
    renderer: MarkerRenderer | None = None,
    progress: bool = True,
) -> tuple[dict[str, float], list[FrameError]]:
    """Render one golden set into ``out/<set_name>/`` and write its ``truth.json``.

    Returns the speed statistics and the frames that failed (the run goes on
    past a failing frame; its entry is left out of the ground truth).
    """
    if set_name not in _SETS:
        raise InvalidArgumentError("set_name", f"unknown golden set {set_name!r}")
    description, make_specs = _SETS[set_name]
    specs = make_specs()
    folder = Path(out) / set_name
    for old in list(folder.glob("frames/*.png")) + list(folder.glob("noisy/*.png")):
        old.unlink()
    own = renderer is None
    r = renderer if renderer is not None else MarkerRenderer(thesis_camera_model())
    frames: list[dict[str, Any]] = []
    errors: list[FrameError] = []
    bar = _Progress(set_name, len(specs)) if progress else None
    images: dict[int, str] = {}
    pinned = 0
    try:
        for i, spec in enumerate(specs):
            render_s = 0.0
            try:
                img, rel, render_s = _frame_image(r, spec, i, folder, images)
                images[i] = rel
                entry = _frame_truth(r, spec, i, set_name)
                entry["image"] = rel
                entry["sha256"] = hashlib.sha256((folder / rel).read_bytes()).hexdigest()
                entry["noisy_image"] = None
                wanted = pinned < _PINNED_NOISY.get(set_name, 0)
                if wanted and spec.noise_stddev > 0 and entry["markers"]:
                    _write_noisy(entry, img, spec, i, folder)
                    pinned += 1
                frames.append(entry)
            except Exception as exc:  # a long run reports a bad frame and goes on
                errors.append(FrameError(set_name, i, f"{type(exc).__name__}: {exc}"))
            if bar is not None:
                bar.step(render_s)
    finally:
        if own:
            r.close()
    stats = bar.close() if bar is not None else {"frames": float(len(frames))}
    doc = _truth_document(set_name, description, r.camera.to_json(), errors, frames)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "truth.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return stats, errors


# --------------------------------------------------------------------------- command line


def _folder_size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agvloc.simulation.data.golden",
        description="Regenerate the golden image sets.",
    )
    parser.add_argument("--out", default=str(GOLDEN_ROOT), help="output folder (%(default)s)")
    parser.add_argument("--only", nargs="*", choices=SET_NAMES, help="render only these sets")
    parser.add_argument(
        "--no-manifest",
        action="store_true",
        help="do not run `python -m agvloc.fixtures.manifest update` afterwards",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    names = args.only or list(SET_NAMES)
    all_errors: list[FrameError] = []
    total_frames, total_s = 0.0, 0.0
    with MarkerRenderer(thesis_camera_model()) as renderer:
        for name in names:
            stats, errors = generate(name, out, renderer)
            all_errors += errors
            total_frames += stats["frames"]
            total_s += stats["seconds"]
            print(
                f"{name}: {int(stats['frames'])} frames, {stats['frames_per_s']:.1f} frames/s "
                f"overall, {stats['render_frames_per_s']:.1f} frames/s rendering alone"
            )
    size = _folder_size(out)
    print(
        f"total: {int(total_frames)} frames in {total_s:.1f} s "
        f"({total_frames / max(total_s, 1e-9):.1f} frames/s); "
        f"{size / 2**20:.1f} MiB (budget {SIZE_BUDGET_BYTES / 2**20:.0f} MiB)"
    )
    for e in all_errors:
        print(f"FAILED {e.set_name}[{e.index}]: {e.problem}", file=sys.stderr)
    if size > SIZE_BUDGET_BYTES:
        print("the golden sets exceed their size budget", file=sys.stderr)
    if not args.no_manifest and out.resolve() == GOLDEN_ROOT.resolve():
        res = subprocess.run(
            [sys.executable, "-m", "agvloc.fixtures.manifest", "update", "--split", "golden"],
            check=False,
        )
        if res.returncode != 0:
            print("manifest update failed", file=sys.stderr)
            return 1
    return 1 if all_errors or size > SIZE_BUDGET_BYTES else 0


if __name__ == "__main__":
    raise SystemExit(main())
