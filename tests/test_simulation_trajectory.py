"""Trajectories: the S paths of eqs 8.2 and 8.4, their kinematics, and the IMU they drive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.imu import ImuModel
from agvloc.simulation.data.scenario import Scenario, load_scenarios, region_of
from agvloc.simulation.data.trajectory import (
    SPath,
    imu_readings,
    s_path_trajectory,
    stationary_trajectory,
)


@pytest.fixture(scope="module")
def scen() -> dict[str, Scenario]:
    return load_scenarios()


@pytest.mark.parametrize("name", ["indoor_moving", "outdoor_moving_80"])
def test_s_path_joins_the_printed_end_points(scen: dict[str, Scenario], name: str) -> None:
    sc = scen[name]
    path = sc.s_path()
    xy, heading, _ = path.evaluate([0.0, path.length])
    np.testing.assert_allclose(xy[0], sc.start_position[:2], atol=1e-12)
    assert sc.end_position is not None
    np.testing.assert_allclose(xy[1], sc.end_position[:2], atol=1e-9)
    # eqs 8.2 / 8.4: the end heading equals the start heading
    assert heading[0] == pytest.approx(sc.start_yaw)
    assert heading[1] == pytest.approx(sc.start_yaw, abs=1e-12)


@pytest.mark.parametrize("name", ["indoor_moving", "outdoor_moving_80"])
def test_path_length_matches_a_dense_polyline(scen: dict[str, Scenario], name: str) -> None:
    path = scen[name].s_path()
    s = np.linspace(0.0, path.length, 200_001)
    xy, _, _ = path.evaluate(s)
    poly = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    assert poly == pytest.approx(path.length, rel=1e-8)


def test_indoor_path_is_the_golden_set_path(scen: dict[str, Scenario]) -> None:
    # agvloc.simulation.data.golden.s_path is another engineer's implementation of the same path
    from agvloc.simulation.data.golden import s_path

    path = scen["indoor_moving"].s_path()
    ref = np.array(s_path(step_m=2.0))
    s = [*np.arange(0.0, path.length, 2.0).tolist(), path.length]
    xy, heading, _ = path.evaluate(s)
    np.testing.assert_allclose(xy, ref[:, :2], atol=1e-9)
    np.testing.assert_allclose(heading, ref[:, 2], atol=1e-9)


def test_one_left_and_one_right_turn(scen: dict[str, Scenario]) -> None:
    for name, first in (("indoor_moving", 1.0), ("outdoor_moving_80", -1.0)):
        tr = scen[name].trajectory()
        w = tr.angular_velocity[:, 2]
        signs = np.sign(w[np.abs(w) > 1e-9])
        changes = np.flatnonzero(np.diff(signs) != 0)
        assert signs[0] == first and len(changes) == 1  # two turns, opposite sides
        # each turn is a quarter circle: the yaw rate integrates to +-pi/2
        dt = np.diff(tr.times)[0]
        assert np.sum(np.clip(w, 0, None)) * dt == pytest.approx(math.pi / 2, rel=0.05)


def test_trajectories_stay_in_the_corridor_and_on_the_road(scen: dict[str, Scenario]) -> None:
    for name in ("indoor_moving", "outdoor_moving_80", "outdoor_moving_75"):
        sc = scen[name]
        xy, _, _ = sc.s_path().evaluate(np.linspace(0, sc.s_path().length, 5000))
        assert np.all(region_of(sc.environment, xy)), name


def test_kinematics_agree_with_finite_differences(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_moving_80"]
    path = sc.s_path()
    tr = s_path_trajectory(path, speed=5.0, height=0.35, rate_hz=600.0, hold_s=1.0)
    t, p = tr.times, tr.positions
    v = np.gradient(p, t, axis=0)
    a = np.gradient(v, t, axis=0)
    yaw_rate = np.gradient(np.unwrap(tr.rpy[:, 2]), t)
    # away from the curvature and acceleration steps the analytic values must match
    kappa_jump = np.abs(np.diff(tr.angular_velocity[:, 2], prepend=0.0)) > 1e-6
    accel_jump = np.abs(np.diff(tr.acceleration_world, axis=0, prepend=0.0)).max(axis=1) > 1e-6
    smooth = ~np.convolve(kappa_jump | accel_jump, np.ones(9), "same").astype(bool)
    smooth[:5] = smooth[-5:] = False
    np.testing.assert_allclose(np.linalg.norm(v[smooth, :2], axis=1), tr.speed[smooth], atol=1e-4)
    np.testing.assert_allclose(a[smooth], tr.acceleration_world[smooth], atol=2e-3)
    np.testing.assert_allclose(yaw_rate[smooth], tr.angular_velocity[smooth, 2], atol=1e-4)


def test_speed_profile_hold_ramp_cruise(scen: dict[str, Scenario]) -> None:
    tr = scen["indoor_moving"].trajectory()
    assert np.all(tr.speed[tr.times < 3.0] == 0.0)
    assert tr.speed.max() == pytest.approx(5.0)
    # 113.39 m at 5 m/s after the 3 s hold and a 1 s ramp (2.5 m): 3 + 1 + 110.89 / 5
    assert tr.duration == pytest.approx(
        3.0 + 1.0 + (scen["indoor_moving"].s_path().length - 2.5) / 5.0, abs=1 / 15
    )


def test_stationary_imu_reads_gravity_up() -> None:
    tr = stationary_trajectory((-37, -80, 0.35), (0, 0, 1.57), 10.0)
    assert len(tr) == 151  # 10 s at 15 Hz, both ends
    clean = imu_readings(tr, ImuModel(gravity=9.8), 0)
    np.testing.assert_allclose(clean.accelerometer, np.tile([0.0, 0.0, 9.8], (151, 1)), atol=1e-12)
    noisy = imu_readings(
        tr, ImuModel(accelerometer_noise_std=0.1, gyroscope_noise_std=0.1, gravity=9.8), 3
    )
    assert np.std(noisy.gyroscope) == pytest.approx(0.1, rel=0.15)
    again = imu_readings(
        tr, ImuModel(accelerometer_noise_std=0.1, gyroscope_noise_std=0.1, gravity=9.8), 3
    )
    np.testing.assert_array_equal(noisy.gyroscope, again.gyroscope)  # seeded


def test_turning_imu_reads_the_centripetal_acceleration(scen: dict[str, Scenario]) -> None:
    tr = scen["outdoor_moving_80"].trajectory()
    imu = imu_readings(tr, ImuModel(gravity=9.8), 0)
    turning = np.abs(tr.angular_velocity[:, 2]) > 0.1
    # hand-worked: v = 5 m/s on r = 12 m gives v^2 / r = 2.083 m/s^2 to the inside
    lateral = imu.accelerometer[turning, 1]
    np.testing.assert_allclose(np.abs(lateral), 25.0 / 12.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(imu.gyroscope[turning, 2]), 5.0 / 12.0, atol=1e-12)


def test_bad_paths_name_the_argument() -> None:
    with pytest.raises(InvalidArgumentError) as e:
        SPath((0, 0), 0.0, (50, -30), 20.0, (8, 8), "left")
    assert e.value.argument == "end_xy"
    with pytest.raises(InvalidArgumentError) as e:
        SPath((0, 0), 0.0, (50, 30), 20.0, (8, 8), "up")  # type: ignore[arg-type]
    assert e.value.argument == "first_turn"
    with pytest.raises(InvalidArgumentError) as e:
        SPath((0, 0), 0.0, (50, 30), 20.0, (-1, 8), "left")
    assert e.value.argument == "radii"
    path = SPath((0, 0), 0.0, (50, 30), 20.0, (8, 8), "left")
    with pytest.raises(InvalidArgumentError) as e:
        s_path_trajectory(path, speed=0.0, height=0.35)
    assert e.value.argument == "speed"
    with pytest.raises(InvalidArgumentError) as e:
        stationary_trajectory((0, 0, 0), (0, 0, 0), -1.0)
    assert e.value.argument == "duration"


def test_yaw_error_wraps_and_keeps_missing_estimates_missing() -> None:
    # At rest with yaw 3.0 rad: an estimate of -3.0 is 2 pi - 6 = 0.283 rad off, not 6 rad;
    # a NaN estimate (an epoch without a fix) stays NaN instead of being refused.
    traj = stationary_trajectory([0.0, 0.0, 0.0], [0.0, 0.0, 3.0], duration=0.2, rate_hz=10.0)
    est = np.full((2, len(traj)), 3.1)
    est[0, 0] = -3.0
    est[1, 1] = np.nan
    err = traj.yaw_error(est)
    assert err[0, 0] == pytest.approx(2 * math.pi - 6.0, abs=1e-12)
    assert err[0, 1] == pytest.approx(0.1, abs=1e-12)
    assert math.isnan(err[1, 1]) and np.isfinite(np.delete(err[1], 1)).all()
    with pytest.raises(ShapeError) as exc:
        traj.yaw_error(np.zeros(len(traj) + 1))
    assert exc.value.argument == "yaw"
