"""Speed of the batched camera and frame paths, each beside its peer.

Groups (compare within a group; ratios, never absolute times):

- ``camera-project-1e6``: ``agvloc.reference.camera.project_points`` vs
  ``cv2.projectPoints``, 1e6 world points with a pose and plumb_bob distortion.
- ``camera-undistort-1e5``: ``agvloc.reference.camera.undistort_pixels`` (Newton to
  convergence) vs ``cv2.undistortPoints`` with tight criteria (COUNT + EPS, 50
  iterations, 1e-12) -- OpenCV's default of 5 fixed iterations is not a peer:
  it stops about 1e-2 px short with this distortion.
- ``frames-compose-1e5``: ``agvloc.reference.frames.compose`` vs scipy ``Rotation``
  multiplication plus ``apply`` + add for the translation, 1e5 pairs.
- ``frames-quaternion-roundtrip-1e5``: ``quaternion_to_matrix`` then
  ``matrix_to_quaternion`` vs scipy ``from_quat().as_matrix()`` then
  ``from_matrix().as_quat()``, 1e5 quaternions.

The reference validates its inputs (finite, shapes, proper rotations) inside
the timed call; the peers get prebuilt inputs (scipy ``Rotation`` objects are
built outside the timed region for the compose group, as a caller holding
rotations would). Every benchmark also checks its result against the peer, so
a fast wrong answer cannot pass.

Run: ``.venv/bin/pytest benchmarks/test_bench_camera_frames.py
--benchmark-group-by=group --benchmark-columns=min,median,mean,rounds``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agvloc.reference import camera, frames

SEED = 20201


@pytest.fixture(scope="module")
def projection_case() -> dict[str, Any]:
    rng = np.random.default_rng(SEED)
    n = 1_000_000
    R = Rotation.from_rotvec(rng.normal(0.0, 0.3, 3)).as_matrix()
    T = rng.uniform(-1.0, 1.0, 3)
    z = rng.uniform(1.0, 30.0, n)
    cam = np.stack([rng.uniform(-0.7, 0.7, n) * z, rng.uniform(-0.7, 0.7, n) * z, z], axis=1)
    points = (cam - T) @ R  # world points in front of the camera
    intr = camera.thesis_camera("pixel_center")
    dist = np.array([-0.12, 0.03, 0.001, -0.0005, -0.004])
    rvec, _ = cv2.Rodrigues(R)
    return {
        "points": np.ascontiguousarray(points),
        "K": intr,
        "Kmat": intr.matrix,
        "R": R,
        "T": T,
        "rvec": rvec,
        "dist": dist,
    }


def _project_cv2(case: dict[str, Any]) -> np.ndarray:
    out, _ = cv2.projectPoints(case["points"], case["rvec"], case["T"], case["Kmat"], case["dist"])
    return out.reshape(-1, 2)


def _project_reference(case: dict[str, Any]) -> np.ndarray:
    return camera.project_points(case["points"], case["K"], case["R"], case["T"], case["dist"])


@pytest.mark.benchmark(group="camera-project-1e6")
@pytest.mark.parametrize("impl", ["reference", "opencv"])
def test_bench_project_points(benchmark: Any, projection_case: dict[str, Any], impl: str) -> None:
    fn: Callable[[dict[str, Any]], np.ndarray] = (
        _project_reference if impl == "reference" else _project_cv2
    )
    result = benchmark(fn, projection_case)
    np.testing.assert_allclose(result[:1000], _project_cv2(projection_case)[:1000], atol=1e-6)


CV_TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


@pytest.fixture(scope="module")
def undistort_case(projection_case: dict[str, Any]) -> dict[str, Any]:
    rng = np.random.default_rng(SEED)
    intr = projection_case["K"]
    ideal = rng.uniform(-0.8, 0.8, (100_000, 2)) * intr.fx + [intr.cx, intr.cy]
    observed = camera.distort_pixels(ideal, intr, projection_case["dist"])
    return {
        "ideal": ideal,
        "observed": observed,
        "K": intr,
        "Kmat": intr.matrix,
        "dist": projection_case["dist"],
    }


def _undistort_reference(c: dict[str, Any]) -> np.ndarray:
    return camera.undistort_pixels(c["observed"], c["K"], c["dist"])


def _undistort_cv2(c: dict[str, Any]) -> np.ndarray:
    out = cv2.undistortPoints(
        c["observed"].reshape(-1, 1, 2), c["Kmat"], c["dist"], P=c["Kmat"], criteria=CV_TIGHT
    )
    return out.reshape(-1, 2)


@pytest.mark.benchmark(group="camera-undistort-1e5")
@pytest.mark.parametrize("impl", ["reference", "opencv"])
def test_bench_undistort(benchmark: Any, undistort_case: dict[str, Any], impl: str) -> None:
    fn = _undistort_reference if impl == "reference" else _undistort_cv2
    result = benchmark(fn, undistort_case)
    np.testing.assert_allclose(result, undistort_case["ideal"], atol=1e-8)


@pytest.fixture(scope="module")
def compose_case() -> dict[str, Any]:
    rng = np.random.default_rng(SEED)
    n = 100_000
    r_ab = Rotation.random(n, random_state=rng)
    r_bc = Rotation.random(n, random_state=rng)
    return {
        "r_ab": r_ab,
        "r_bc": r_bc,
        "R_ab": r_ab.as_matrix(),
        "R_bc": r_bc.as_matrix(),
        "t_ab": rng.normal(size=(n, 3)),
        "t_bc": rng.normal(size=(n, 3)),
    }


def _compose_scipy(c: dict[str, Any]) -> tuple[Rotation, np.ndarray]:
    return c["r_bc"] * c["r_ab"], c["r_bc"].apply(c["t_ab"]) + c["t_bc"]


def _compose_reference(c: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    return frames.compose(c["R_bc"], c["t_bc"], c["R_ab"], c["t_ab"])


@pytest.mark.benchmark(group="frames-compose-1e5")
@pytest.mark.parametrize("impl", ["reference", "scipy"])
def test_bench_compose(benchmark: Any, compose_case: dict[str, Any], impl: str) -> None:
    if impl == "reference":
        R, t = benchmark(_compose_reference, compose_case)
    else:
        rot, t = benchmark(_compose_scipy, compose_case)
        R = rot.as_matrix()
    peer_rot, peer_t = _compose_scipy(compose_case)
    np.testing.assert_allclose(R, peer_rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(t, peer_t, atol=1e-12)


@pytest.fixture(scope="module")
def quaternion_case() -> np.ndarray:
    return Rotation.random(100_000, random_state=np.random.default_rng(SEED)).as_quat()


def _roundtrip_reference(q: np.ndarray) -> np.ndarray:
    return frames.matrix_to_quaternion(frames.quaternion_to_matrix(q))


def _roundtrip_scipy(q: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(Rotation.from_quat(q).as_matrix()).as_quat(canonical=True)


@pytest.mark.benchmark(group="frames-quaternion-roundtrip-1e5")
@pytest.mark.parametrize("impl", ["reference", "scipy"])
def test_bench_quaternion_roundtrip(benchmark: Any, quaternion_case: np.ndarray, impl: str) -> None:
    fn = _roundtrip_reference if impl == "reference" else _roundtrip_scipy
    result = benchmark(fn, quaternion_case)
    np.testing.assert_allclose(
        result, Rotation.from_quat(quaternion_case).as_quat(canonical=True), atol=1e-12
    )
