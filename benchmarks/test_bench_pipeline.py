"""Per-step cost of the indoor pipeline (render, detect, pose, fuse; three cameras).

The thesis's indoor localizer must keep up with its cameras: three of them at 15 frames/s
(Table 7.3), so one *step* (three frames) has a budget of 1/15 s = 66.7 ms. Groups (compare
within a group; ratios, never absolute times):

- ``pipeline-step``: one whole step at poses along the chapter-8 S path (eq 8.2):
  render the three cameras (pyrender/OSMesa), add the camera noise, detect, IPPE pose and
  frame chain with the gates, EKF predict + update. ``reference-alvar`` runs the project's
  detector on the thesis's ALVAR markers; ``opencv-aruco-detect`` is the same pipeline with
  the detect stage replaced by ``cv2.aruco.ArucoDetector`` (SUBPIX) on the same world drawn
  with ArUco markers (OpenCV cannot read ALVAR), and ``reference-aruco`` is the project's
  detector on those ArUco frames.
- ``pipeline-vehicle-side``: the same step without the simulator's share (render and
  noise): detect three pre-rendered noisy frames, pose + chain, EKF -- what the vehicle's
  computer does per step, since its cameras make the frames.
- ``pipeline-stage``: the stages of ``reference-alvar`` alone (render 3 cameras, noise 3
  frames, detect 3 frames, pose + chain of the step's detections, EKF step), to see where
  the budget goes.
- ``pipeline-pose``: the step's detections to marker poses, the reference (IPPE square via
  ``agvloc.reference.markers.pose``) beside ``cv2.solvePnP`` with ``SOLVEPNP_ITERATIVE``.
- ``pipeline-fuse``: one EKF step (15 states, marker pose and IMU updates), the reference
  beside filterpy's ``ExtendedKalmanFilter`` with the same matrices.

Each benchmark records ``budget_ms`` (66.7 ms for a step) in ``extra_info``, and
:func:`test_report_budget` prints ``steps per second`` and ``margin = budget / mean`` at the
end. OpenCV runs on one thread: the budget is per core.

Run: ``.venv/bin/pytest benchmarks/test_bench_pipeline.py --benchmark-group-by=group
--benchmark-columns=min,median,mean,rounds -s``.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # before pyrender loads OpenGL
pytest.importorskip("pyrender")

from agvloc.peers.opencv_aruco import opencv_aruco, square_marker_pose
from agvloc.reference import ekf, frames
from agvloc.reference.markers.detector import Detection, detect_markers
from agvloc.reference.markers.pose import estimate_marker_pose
from agvloc.reference.markers.synthetic import add_pixel_noise
from agvloc.simulation.chapter8.indoor import CAMERAS, IndoorWorld, step_estimates
from agvloc.simulation.data.scenario import load_scenarios

RATE_HZ = 15.0
BUDGET_MS = 1000.0 / RATE_HZ  # one step = three frames at 15 frames/s
N_POSES = 12
_RESULTS: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def _single_thread() -> Iterator[None]:
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(before)


@pytest.fixture(scope="module")
def poses() -> list[tuple[np.ndarray, np.ndarray]]:
    """Vehicle poses at N_POSES camera steps spread along the indoor S path (eq 8.2)."""
    sc = load_scenarios()["indoor_moving"]
    tr = sc.trajectory(RATE_HZ)
    moving = np.flatnonzero(tr.speed > 0)
    pick = moving[np.linspace(0, moving.size - 1, N_POSES).astype(int)]
    return [(frames.rpy_to_matrix(tr.rpy[k]), tr.positions[k].copy()) for k in pick]


@pytest.fixture(scope="module")
def worlds() -> Iterator[dict[str, IndoorWorld]]:
    ids = load_scenarios()["indoor_moving"].marker_ids
    made = {d: IndoorWorld(ids, d) for d in ("alvar", "aruco_original")}
    yield made
    for w in made.values():
        w.close()


def _aruco_detect() -> Callable[[np.ndarray, Any], list[Detection]]:
    peer = opencv_aruco("aruco_original", "subpix")  # the wrapper the metrics and the suite use

    def run(img: np.ndarray, ids: Any) -> list[Detection]:
        return [d for d in peer(img) if d.marker_id in ids]

    return run


def _reference_detect(dictionary: str) -> Callable[[np.ndarray, Any], list[Detection]]:
    def run(img: np.ndarray, ids: Any) -> list[Detection]:
        return detect_markers(img, dictionary=dictionary, expected_ids=ids)

    return run


class _Fuser:
    """One 15-state EKF at 15 Hz: predict, marker-pose update, IMU update (2D mode)."""

    def __init__(self) -> None:
        self.x = np.zeros(ekf.STATE_SIZE)
        self.x[0:2] = (80.0, 13.0)
        self.P = np.eye(ekf.STATE_SIZE) * 0.1
        z2, r2, idx2 = ekf.two_d_pseudo_measurement()
        self.imu_idx = (11, 12, 13, *idx2)
        self.R_imu = np.zeros((10, 10))
        self.R_imu[:3, :3] = 0.01 * np.eye(3)
        self.R_imu[3:, 3:] = r2
        self.z2 = z2
        self.R_m = np.diag([1e-4, 1e-4, 1e-5])

    def step(self, xyyaw: tuple[float, float, float] | None) -> None:
        self.x, self.P = ekf.predict(
            self.x, self.P, 1 / RATE_HZ, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, q_convention="rate"
        )
        if xyyaw is not None:
            r = ekf.update(self.x, self.P, np.asarray(xyyaw), self.R_m, (0, 1, 5))
            self.x, self.P = r.x, r.P
        z = np.concatenate([[0.0, 0.0, 0.0], self.z2])
        r = ekf.update(self.x, self.P, z, self.R_imu, self.imu_idx)
        self.x, self.P = r.x, r.P


def _step_function(
    world: IndoorWorld,
    detect: Callable[[np.ndarray, Any], list[Detection]],
    poses: list[tuple[np.ndarray, np.ndarray]],
) -> Callable[[], int]:
    cycle = itertools.cycle(poses)
    rng = np.random.default_rng(0)
    fuser = _Fuser()
    ids = frozenset(world.marker_poses)

    def step() -> int:
        R_v_w, t_v_w = next(cycle)
        dets: dict[str, list[Detection]] = {}
        for cam in CAMERAS:
            r_cw, t_cw = world.camera_pose(cam, R_v_w, t_v_w)
            if not world.may_see_markers(r_cw, t_cw):
                dets[cam] = []
                continue
            img = add_pixel_noise(world.render(r_cw, t_cw), rng=rng)
            dets[cam] = detect(img, ids)
        res = step_estimates(world, dets, 1.0, 20.0, thesis_chain=False)
        fuser.step(res.xyyaw["corrected"])
        return res.accepted

    return step


STEP_CASES = [
    ("reference-alvar", "alvar", lambda: _reference_detect("alvar")),
    ("reference-aruco", "aruco_original", lambda: _reference_detect("aruco_original")),
    ("opencv-aruco-detect", "aruco_original", _aruco_detect),
]


def _record(benchmark: Any, key: str) -> None:
    stats = getattr(benchmark, "stats", None)
    if stats is not None and getattr(stats, "stats", None) is not None:
        _RESULTS[key] = float(stats.stats.mean) * 1e3


@pytest.mark.parametrize(
    ("name", "dictionary", "factory"), STEP_CASES, ids=[c[0] for c in STEP_CASES]
)
def test_pipeline_step(
    benchmark: Any,
    worlds: dict[str, IndoorWorld],
    poses: list[tuple[np.ndarray, np.ndarray]],
    name: str,
    dictionary: str,
    factory: Callable[[], Callable[[np.ndarray, Any], list[Detection]]],
) -> None:
    step = _step_function(worlds[dictionary], factory(), poses)
    accepted = sum(step() for _ in poses)  # warm-up; accepted detections over the path
    benchmark.group = "pipeline-step"
    benchmark.extra_info.update(budget_ms=BUDGET_MS, poses=len(poses), accepted=accepted)
    benchmark.pedantic(step, rounds=2 * len(poses), iterations=1, warmup_rounds=1)
    # a fast pipeline that localizes nothing is not fast
    assert accepted >= len(poses) // 2, f"{name} accepted {accepted} detections"
    _record(benchmark, f"pipeline-step:{name}")


@pytest.fixture(scope="module")
def noisy_world_frames(
    worlds: dict[str, IndoorWorld], poses: list[tuple[np.ndarray, np.ndarray]]
) -> dict[str, list[dict[str, np.ndarray | None]]]:
    """Noisy frames of both worlds at every pose (None where a camera sees no marker)."""
    rng = np.random.default_rng(3)
    out: dict[str, list[dict[str, np.ndarray | None]]] = {}
    for name, w in worlds.items():
        steps = []
        for R_v_w, t_v_w in poses:
            step: dict[str, np.ndarray | None] = {}
            for cam in CAMERAS:
                r_cw, t_cw = w.camera_pose(cam, R_v_w, t_v_w)
                step[cam] = (
                    add_pixel_noise(w.render(r_cw, t_cw), rng=rng)
                    if w.may_see_markers(r_cw, t_cw)
                    else None
                )
            steps.append(step)
        out[name] = steps
    return out


@pytest.mark.parametrize(
    ("name", "dictionary", "factory"), STEP_CASES, ids=[c[0] for c in STEP_CASES]
)
def test_vehicle_side_step(
    benchmark: Any,
    worlds: dict[str, IndoorWorld],
    noisy_world_frames: dict[str, list[dict[str, np.ndarray | None]]],
    name: str,
    dictionary: str,
    factory: Callable[[], Callable[[np.ndarray, Any], list[Detection]]],
) -> None:
    """What the vehicle computes per step (the camera makes the frames): detect the three
    frames, pose + chain, EKF; the simulator's render and noise are left out."""
    world = worlds[dictionary]
    detect = factory()
    ids = frozenset(world.marker_poses)
    fuser = _Fuser()
    steps = noisy_world_frames[dictionary]
    cycle = itertools.cycle(steps)

    def step() -> int:
        frames_ = next(cycle)
        dets = {cam: ([] if img is None else detect(img, ids)) for cam, img in frames_.items()}
        res = step_estimates(world, dets, 1.0, 20.0, thesis_chain=False)
        fuser.step(res.xyyaw["corrected"])
        return res.accepted

    accepted = sum(step() for _ in steps)
    benchmark.group = "pipeline-vehicle-side"
    benchmark.extra_info.update(budget_ms=BUDGET_MS, poses=len(steps), accepted=accepted)
    benchmark.pedantic(step, rounds=3 * len(steps), iterations=1, warmup_rounds=1)
    assert accepted >= len(steps) // 2, f"{name} accepted {accepted} detections"
    _record(benchmark, f"pipeline-vehicle-side:{name}")


@pytest.fixture(scope="module")
def clean_frames(
    worlds: dict[str, IndoorWorld], poses: list[tuple[np.ndarray, np.ndarray]]
) -> list[list[np.ndarray]]:
    w = worlds["alvar"]
    out = []
    for R_v_w, t_v_w in poses:
        out.append([w.render(*w.camera_pose(cam, R_v_w, t_v_w)) for cam in CAMERAS])
    return out


def test_stage_render(
    benchmark: Any, worlds: dict[str, IndoorWorld], poses: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    w = worlds["alvar"]
    cycle = itertools.cycle(poses)

    def render() -> None:
        R_v_w, t_v_w = next(cycle)
        for cam in CAMERAS:
            w.render(*w.camera_pose(cam, R_v_w, t_v_w))

    benchmark.group = "pipeline-stage"
    benchmark.extra_info.update(budget_ms=BUDGET_MS)
    benchmark.pedantic(render, rounds=2 * len(poses), iterations=1, warmup_rounds=1)
    _record(benchmark, "pipeline-stage:render")


def test_stage_noise(benchmark: Any, clean_frames: list[list[np.ndarray]]) -> None:
    cycle = itertools.cycle(clean_frames)
    rng = np.random.default_rng(1)
    benchmark.group = "pipeline-stage"
    benchmark.extra_info.update(budget_ms=BUDGET_MS)
    benchmark.pedantic(
        lambda: [add_pixel_noise(f, rng=rng) for f in next(cycle)],
        rounds=2 * len(clean_frames),
        iterations=1,
        warmup_rounds=1,
    )
    _record(benchmark, "pipeline-stage:noise")


@pytest.fixture(scope="module")
def noisy_frames(clean_frames: list[list[np.ndarray]]) -> list[list[np.ndarray]]:
    rng = np.random.default_rng(2)
    return [[add_pixel_noise(f, rng=rng) for f in step] for step in clean_frames]


def test_stage_detect(
    benchmark: Any, worlds: dict[str, IndoorWorld], noisy_frames: list[list[np.ndarray]]
) -> None:
    ids = frozenset(worlds["alvar"].marker_poses)
    cycle = itertools.cycle(noisy_frames)
    found = sum(len(detect_markers(f, expected_ids=ids)) for s in noisy_frames for f in s)
    benchmark.group = "pipeline-stage"
    benchmark.extra_info.update(budget_ms=BUDGET_MS, detections=found)
    benchmark.pedantic(
        lambda: [detect_markers(f, expected_ids=ids) for f in next(cycle)],
        rounds=2 * len(noisy_frames),
        iterations=1,
        warmup_rounds=1,
    )
    assert found > 0
    _record(benchmark, "pipeline-stage:detect")


@pytest.fixture(scope="module")
def step_detections(
    worlds: dict[str, IndoorWorld], noisy_frames: list[list[np.ndarray]]
) -> list[dict[str, list[Detection]]]:
    ids = frozenset(worlds["alvar"].marker_poses)
    return [
        {cam: detect_markers(f, expected_ids=ids) for cam, f in zip(CAMERAS, s, strict=True)}
        for s in noisy_frames
    ]


def test_stage_pose_and_chain(
    benchmark: Any,
    worlds: dict[str, IndoorWorld],
    step_detections: list[dict[str, list[Detection]]],
) -> None:
    w = worlds["alvar"]
    cycle = itertools.cycle(step_detections)
    benchmark.group = "pipeline-stage"
    benchmark.extra_info.update(budget_ms=BUDGET_MS)
    benchmark.pedantic(
        lambda: step_estimates(w, next(cycle), 1.0, 20.0, thesis_chain=False),
        rounds=4 * len(step_detections),
        iterations=1,
        warmup_rounds=1,
    )
    _record(benchmark, "pipeline-stage:pose+chain")


def test_stage_fuse(benchmark: Any) -> None:
    fuser = _Fuser()
    benchmark.group = "pipeline-stage"
    benchmark.extra_info.update(budget_ms=BUDGET_MS)
    benchmark(lambda: fuser.step((80.0, 13.0, 0.0)))
    _record(benchmark, "pipeline-stage:fuse")


def _all_corners(step_detections: list[dict[str, list[Detection]]]) -> list[np.ndarray]:
    return [d.corners for s in step_detections for dets in s.values() for d in dets]


def test_pose_reference_ippe(
    benchmark: Any,
    worlds: dict[str, IndoorWorld],
    step_detections: list[dict[str, list[Detection]]],
) -> None:
    K = worlds["alvar"].K
    corners = _all_corners(step_detections)
    assert corners
    benchmark.group = "pipeline-pose"
    benchmark.extra_info.update(detections=len(corners))

    def run() -> None:
        for c in corners:
            estimate_marker_pose(c, 1.0, K)

    benchmark.pedantic(run, rounds=20, iterations=1, warmup_rounds=1)


def test_pose_opencv_iterative(
    benchmark: Any,
    worlds: dict[str, IndoorWorld],
    step_detections: list[dict[str, list[Detection]]],
) -> None:
    K = worlds["alvar"].K
    corners = _all_corners(step_detections)
    obj = np.array([[-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0], [-0.5, -0.5, 0]])
    benchmark.group = "pipeline-pose"
    benchmark.extra_info.update(detections=len(corners))
    # the peer must solve the same problem: both explain the corners to within a pixel
    # (their poses may differ where IPPE reports the view as ambiguous)
    for c in corners:
        pose = square_marker_pose(c, K, 1.0, "iterative")
        assert pose is not None
        rvec = cv2.Rodrigues(pose[0])[0]
        proj, _ = cv2.projectPoints(obj, rvec, pose[1], K, None)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - c) ** 2, axis=1))))
        assert rms < 1.0
        assert estimate_marker_pose(c, 1.0, K).reprojection_error < 1.0

    def run() -> None:
        for c in corners:
            square_marker_pose(c, K, 1.0, "iterative")

    benchmark.pedantic(run, rounds=20, iterations=1, warmup_rounds=1)


def test_fuse_reference(benchmark: Any) -> None:
    fuser = _Fuser()
    benchmark.group = "pipeline-fuse"
    benchmark(lambda: fuser.step((80.0, 13.0, 0.0)))


def test_fuse_filterpy(benchmark: Any) -> None:
    kalman = pytest.importorskip("filterpy.kalman")
    f = kalman.ExtendedKalmanFilter(dim_x=15, dim_z=3)
    f.x = np.zeros((15, 1))
    f.x[0:2, 0] = (80.0, 13.0)
    f.P = np.eye(15) * 0.1
    f.Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE / RATE_HZ
    dt = 1 / RATE_HZ
    z2, r2, idx2 = ekf.two_d_pseudo_measurement()
    imu_idx = (11, 12, 13, *idx2)
    H_m = np.zeros((3, 15))
    H_m[[0, 1, 2], [0, 1, 5]] = 1.0
    H_i = np.zeros((10, 15))
    H_i[np.arange(10), imu_idx] = 1.0
    R_i = np.zeros((10, 10))
    R_i[:3, :3] = 0.01 * np.eye(3)
    R_i[3:, 3:] = r2
    R_m = np.diag([1e-4, 1e-4, 1e-5])
    z_m = np.array([[80.0], [13.0], [0.0]])
    z_i = np.concatenate([[0.0, 0.0, 0.0], z2])[:, None]

    def step() -> None:
        f.F = ekf.transition_jacobian(f.x[:, 0], dt)
        f.x = ekf.transition(f.x[:, 0], dt)[:, None]
        f.P = f.F @ f.P @ f.F.T + f.Q
        f.update(z_m, lambda _x: H_m, lambda x: H_m @ x, R=R_m)
        f.update(z_i, lambda _x: H_i, lambda x: H_i @ x, R=R_i)

    benchmark.group = "pipeline-fuse"
    benchmark(step)


def test_report_budget() -> None:
    """Print steps per second and the margin against the 15 steps/s budget (no assertion
    on time: speed is reported, not asserted)."""
    if not _RESULTS:
        pytest.skip("no benchmark ran (--benchmark-disable?)")
    print("\nindoor pipeline against the real-time budget (3 cameras at 15 frames/s):")
    for key, mean_ms in sorted(_RESULTS.items()):
        print(
            f"  {key:44s} {mean_ms:8.2f} ms  {1000.0 / mean_ms:7.1f} steps/s  "
            f"margin {BUDGET_MS / mean_ms:5.2f}"
        )
