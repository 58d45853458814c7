"""Tests of agvloc.reference.imu (thesis eqs 7.2-7.3, z-up sign).

Independent references: scipy's Rotation (``inv().apply``), hand-worked attitudes, REP-145
(an accelerometer at rest reads +9.81 up), analytic trajectories, sample statistics.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agvloc.fixtures.thesis import imu_spec
from agvloc.reference import ekf, imu
from agvloc.reference.errors import InvalidArgumentError, NonFiniteError, ShapeError


def test_at_rest_level_reads_plus_g_up():
    """REP-145: +g on z at rest. The printed eq 7.2 (p_ddot - g e3) would give -g."""
    f = imu.specific_force([0.0, 0.0, 0.7], [0.0, 0.0, 0.0], gravity=9.81)
    np.testing.assert_allclose(f, [0.0, 0.0, 9.81], atol=1e-12)


def test_rolled_ninety_degrees_reads_g_on_body_y():
    """Roll +90 deg turns the body's left axis (y) up: the reading is +g on y."""
    f = imu.specific_force([np.pi / 2, 0.0, 0.0], [0.0, 0.0, 0.0], gravity=9.8)
    np.testing.assert_allclose(f, [0.0, 9.8, 0.0], atol=1e-12)
    # pitch +90 deg (nose down in REP-103) turns the body's x axis down: -g on x
    f = imu.specific_force([0.0, np.pi / 2, 0.0], [0.0, 0.0, 0.0], gravity=9.8)
    np.testing.assert_allclose(f, [-9.8, 0.0, 0.0], atol=1e-12)


def test_specific_force_matches_scipy():
    rng = np.random.default_rng(72)
    rpy = rng.uniform(-np.pi, np.pi, (30, 3))
    acc = rng.normal(0.0, 2.0, (30, 3))
    g = np.array([0.0, 0.0, imu.STANDARD_GRAVITY])
    expected = Rotation.from_euler("xyz", rpy).inv().apply(acc + g)
    np.testing.assert_allclose(imu.specific_force(rpy, acc), expected, atol=1e-12)


def test_imu_measurement_adds_biases():
    out = imu.imu_measurement(
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.3],
        accelerometer_bias=[0.1, 0.2, 0.3],
        gyroscope_bias=[0.01, 0.0, -0.01],
        gravity=9.8,
    )
    np.testing.assert_allclose(out.accelerometer, [1.1, 0.2, 10.1])
    np.testing.assert_allclose(out.gyroscope, [0.01, 0.0, 0.29])


def test_remove_gravity_inverts_specific_force():
    rng = np.random.default_rng(73)
    rpy = rng.uniform(-np.pi, np.pi, (20, 3))
    acc_world = rng.normal(0.0, 1.0, (20, 3))
    f = imu.specific_force(rpy, acc_world)
    body = imu.remove_gravity(f, rpy)
    expected = Rotation.from_euler("xyz", rpy).inv().apply(acc_world)
    np.testing.assert_allclose(body, expected, atol=1e-12)


def test_body_rates_inverse_of_euler_rate_matrix():
    rng = np.random.default_rng(74)
    for _ in range(20):
        rpy = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        omega = rng.normal(0, 1, 3)
        rates = ekf.euler_rate_matrix(rpy) @ omega
        np.testing.assert_allclose(imu.body_rates_from_euler_rates(rpy, rates), omega, atol=1e-12)


def test_imu_from_trajectory_constant_turn():
    """A level vehicle on a circle of radius 10 m at yaw rate 0.2 rad/s, speed 2 m/s.

    Body frame: forward speed constant, centripetal acceleration v w = 0.4 m/s^2 to the
    left (+y), yaw rate 0.2 on z, gravity +g on z.
    """
    w, radius = 0.2, 10.0
    t = np.linspace(0.0, 5.0, 2001)
    pos = np.stack([radius * np.sin(w * t), radius * (1 - np.cos(w * t)), np.zeros_like(t)], 1)
    rpy = np.stack([np.zeros_like(t), np.zeros_like(t), ekf.wrap_angle(w * t)], 1)
    out = imu.imu_from_trajectory(t, pos, rpy, imu.ImuModel(gravity=9.8))
    inner = slice(5, -5)
    np.testing.assert_allclose(out.gyroscope[inner], np.tile([0.0, 0.0, w], (1991, 1)), atol=1e-9)
    expected = np.tile([0.0, w * w * radius, 9.8], (1991, 1))
    np.testing.assert_allclose(out.accelerometer[inner], expected, atol=1e-5)


def test_simulate_imu_is_seeded_and_has_the_model_statistics():
    model = imu.ImuModel(
        accelerometer_noise_std=0.1,
        gyroscope_noise_std=0.02,
        accelerometer_bias=(0.05, 0.0, -0.05),
        gyroscope_bias=(0.0, 0.01, 0.0),
        gravity=9.8,
    )
    n = 20000
    rpy = np.zeros((n, 3))
    zeros = np.zeros((n, 3))
    a = imu.simulate_imu(rpy, zeros, zeros, model, rng=5)
    b = imu.simulate_imu(rpy, zeros, zeros, model, rng=np.random.default_rng(5))
    c = imu.simulate_imu(rpy, zeros, zeros, model, rng=6)
    np.testing.assert_array_equal(a.accelerometer, b.accelerometer)
    assert not np.array_equal(a.accelerometer, c.accelerometer)
    # mean within 5 standard errors, std within 3%
    se_a, se_w = 5 * 0.1 / np.sqrt(n), 5 * 0.02 / np.sqrt(n)
    np.testing.assert_allclose(a.accelerometer.mean(0), [0.05, 0.0, 9.75], atol=se_a)
    np.testing.assert_allclose(a.gyroscope.mean(0), [0.0, 0.01, 0.0], atol=se_w)
    np.testing.assert_allclose(a.accelerometer.std(0), 0.1, rtol=0.03)
    np.testing.assert_allclose(a.gyroscope.std(0), 0.02, rtol=0.03)


def test_thesis_imu_model_from_fixtures():
    m = imu.ImuModel.thesis(imu_spec())
    assert m.rate_hz == 15.0  # section 7.3.2
    assert m.accelerometer_noise_std == 0.1 and m.gyroscope_noise_std == 0.1
    assert m.accelerometer_bias == (0.0, 0.0, 0.0)  # "no accelerometer bias" (6.4.1)


def test_thesis_imu_model_refuses_what_is_not_an_imu_specification():
    with pytest.raises(InvalidArgumentError) as err:
        imu.ImuModel.thesis(object())  # type: ignore[arg-type]
    assert err.value.argument == "spec"


def test_reference_imports_nothing_of_fixtures():
    """Layering: reference depends on no other package of the project (the thesis's data
    is passed in by the caller, as to ImuModel.thesis)."""
    import ast
    import pathlib

    from agvloc import reference

    for path in pathlib.Path(reference.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else ([a.name for a in node.names] if isinstance(node, ast.Import) else [])
            )
            for name in names:
                assert name.split(".")[0] not in ("fixtures", "conformance", "simulation"), (
                    path,
                    name,
                )


def test_bad_input():
    with pytest.raises(ShapeError) as err:
        imu.specific_force([0.0, 0.0], [0.0, 0.0, 0.0])
    assert err.value.argument == "rpy"
    with pytest.raises(NonFiniteError) as err2:
        imu.specific_force([0.0, 0.0, 0.0], [np.nan, 0.0, 0.0])
    assert err2.value.argument == "acceleration_world"
    with pytest.raises(InvalidArgumentError) as err3:
        imu.specific_force([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], gravity=-9.8)
    assert err3.value.argument == "gravity"
    with pytest.raises(InvalidArgumentError) as err3:
        imu.ImuModel(gyroscope_noise_std=-1.0)
    assert err3.value.argument == "gyroscope_noise_std"
    with pytest.raises(InvalidArgumentError) as err3:
        imu.imu_from_trajectory([0.0, 0.2, 0.1], np.zeros((3, 3)), np.zeros((3, 3)), imu.ImuModel())
    assert err3.value.argument == "times"
    with pytest.raises(ShapeError) as err:
        imu.imu_measurement(np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((5, 3)))
    assert err.value.argument == "angular_velocity"
    with pytest.raises(InvalidArgumentError) as err3:
        imu.simulate_imu(np.zeros(3), np.zeros(3), np.zeros(3), "thesis")  # type: ignore[arg-type]
    assert err3.value.argument == "model"
