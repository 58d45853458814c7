"""Properties of the ``imu`` capability (thesis eqs 7.2-7.3, z-up sign), against scipy.

An accelerometer measures the specific force R^T (p_ddot + g e3) in the body frame
(REP-145: +g up at rest); the gyroscope the body rate. Compared with
``scipy.spatial.transform.Rotation`` computed here.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance.invoke import call_ok
from agvloc.conformance.marks import expect, property_case

CAP = "imu"
seeds = st.integers(0, 2**32 - 1)


@property_case(CAP, "7.2-7.3", "at_rest_reads_plus_g_up")
@given(yaw=st.floats(-3.14, 3.14), g=st.floats(9.7, 9.9))
def test_at_rest(impl, yaw, g):
    zero = [0.0, 0.0, 0.0]
    out = call_ok(
        impl,
        "imu_measurement",
        {
            "rpy": [0.0, 0.0, yaw],
            "acceleration_world": zero,
            "angular_velocity": zero,
            "accelerometer_bias": zero,
            "gyroscope_bias": zero,
            "gravity": g,
        },
    )
    a = np.asarray(out["accelerometer"], dtype=float)
    expect(
        np.allclose(a, [0.0, 0.0, g], atol=1e-12),
        "7.2-7.3",
        f"a level IMU at rest reads {a.tolist()}, not (0, 0, +{g}) (z up, REP-145)",
    )


@property_case(CAP, "7.2-7.3", "specific_force_matches_scipy")
@given(seed=seeds)
def test_matches_scipy(impl, seed):
    rng = np.random.default_rng(seed)
    rpy = rng.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1])
    acc, omega = rng.normal(0, 3, 3), rng.normal(0, 1, 3)
    b_a, b_w = rng.normal(0, 0.1, 3), rng.normal(0, 0.01, 3)
    out = call_ok(
        impl,
        "imu_measurement",
        {
            "rpy": rpy,
            "acceleration_world": acc,
            "angular_velocity": omega,
            "accelerometer_bias": b_a,
            "gyroscope_bias": b_w,
            "gravity": 9.80665,
        },
    )
    want = Rotation.from_euler("xyz", rpy).inv().apply(acc + np.array([0.0, 0.0, 9.80665])) + b_a
    expect(
        np.allclose(np.asarray(out["accelerometer"], float), want, atol=1e-9),
        "7.2-7.3",
        "accelerometer is not R^T (p_ddot + g e3) + b_a",
    )
    expect(
        np.allclose(np.asarray(out["gyroscope"], float), omega + b_w, atol=1e-12),
        "7.2-7.3",
        "gyroscope is not omega + b_w",
    )
