"""Vectors of the ``imu`` capability (thesis 7.3.2, eqs 7.2-7.3 with the z-up sign).

Expected values come from the reference adapter of :mod:`agvloc.reference.imu`, checked against
scipy (``Rotation.from_euler("xyz", rpy).inv().apply(p_ddot + g e3)`` plus the biases) and
hand-worked attitudes (level: +g on z, REP-145; rolled 90 deg: +g on y).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.vectors import VectorFile, oracles
from agvloc.fixtures import thesis

FLAGS = {
    "at_rest": "a vehicle at rest: catches the printed eq 7.2 sign (-g on the up axis)",
    "hand_worked": "numbers worked out by hand in the comment",
    "thesis_world": "a chapter-8 pose (eqs 8.1-8.4) and the IMU of section 7.3.2 "
    "(no accelerometer bias, Gazebo gravity 9.8)",
    "bias": "non-zero accelerometer or gyroscope bias (eqs 7.2-7.3)",
    "moving": "non-zero world acceleration",
    "random": "random valid input (seeded)",
    "invalid_shape": "argument of the wrong shape",
    "non_finite": "NaN or infinity in an argument",
    "negative": "a non-positive gravity",
}

RNG_SEED = 732  # eqs 7.2-7.3


def generate() -> VectorFile:
    v = VectorFile(
        family="imu",
        capability="imu",
        flags=FLAGS,
        header=[
            "Noise-free IMU of thesis eqs 7.2-7.3 in a z-up (REP-103) world: accelerometer "
            "R^T (p_ddot + g e3) + b_a, gyroscope omega + b_w, R = Rz(yaw) Ry(pitch) Rx(roll).",
            "Errata: the printed eq 7.2 has p_ddot - g e3, right only for a z-down world.",
        ],
    )
    g = v.group(
        "imu_measurement",
        "accelerometer and gyroscope readings of eqs 7.2-7.3",
        "scipy Rotation.from_euler('xyz', rpy).inv().apply(p_ddot + g e3) + bias",
        atol=1e-12,
        rtol=1e-12,
    )
    spec = thesis.imu_spec()
    zero = [0.0, 0.0, 0.0]
    b_thesis = spec.accelerometer_bias.tolist()
    sc = thesis.scenarios()
    rng = np.random.default_rng(RNG_SEED)
    cases = [
        ("level at rest: (0, 0, +9.81)", zero, zero, zero, zero, zero, 9.81,
         ["at_rest", "hand_worked"]),
        ("rolled +90 deg at rest: the left axis is up, (0, +9.8, 0)",
         [math.pi / 2, 0.0, 0.0], zero, zero, zero, zero, 9.8, ["at_rest", "hand_worked"]),
        ("pitched +90 deg (nose down) at rest: (-9.8, 0, 0)",
         [0.0, math.pi / 2, 0.0], zero, zero, zero, zero, 9.8, ["at_rest", "hand_worked"]),
        ("indoor stationary (eq 8.1)", sc["indoor_stationary"].start_orientation.tolist(),
         zero, zero, b_thesis, zero, 9.8, ["at_rest", "thesis_world"]),
        ("outdoor stationary (eq 8.3): yaw 1.57", sc["outdoor_stationary_8"].start_orientation
         .tolist(), zero, zero, b_thesis, zero, 9.8, ["at_rest", "thesis_world"]),
        ("yaw 90 deg, accelerating 1 m/s^2 north: body x reads +1",
         [0.0, 0.0, math.pi / 2], [0.0, 1.0, 0.0], [0.0, 0.0, 0.2], zero, zero, 9.8,
         ["moving", "hand_worked"]),
        ("biases: b_a = (0.1, -0.2, 0.05), b_w = (0.01, 0, -0.02)",
         [0.1, -0.2, 0.3], [0.5, 0.0, 0.0], [0.0, 0.1, 0.3], [0.1, -0.2, 0.05],
         [0.01, 0.0, -0.02], 9.80665, ["bias", "moving"]),
    ]  # fmt: skip
    for i in range(4):
        cases.append(
            (
                f"random #{i}",
                rng.uniform(-3, 3, 3).tolist(),
                rng.normal(0, 2, 3).tolist(),
                rng.normal(0, 1, 3).tolist(),
                rng.normal(0, 0.1, 3).tolist(),
                rng.normal(0, 0.01, 3).tolist(),
                9.80665,
                ["random"],
            )
        )
    for comment, rpy, acc, omega, b_a, b_w, grav, flags in cases:
        args = {
            "rpy": rpy,
            "acceleration_world": acc,
            "angular_velocity": omega,
            "accelerometer_bias": b_a,
            "gyroscope_bias": b_w,
            "gravity": grav,
        }
        out = g.expect(comment, args, flags=flags)
        wa, ww = oracles.imu_reading(rpy, acc, omega, b_a, b_w, grav)
        if not (
            np.allclose(out["accelerometer"], wa, atol=1e-12)
            and np.allclose(out["gyroscope"], ww, atol=1e-15)
        ):
            raise AssertionError(f"reference disagrees with scipy on {comment}")
    base = {
        "rpy": zero,
        "acceleration_world": zero,
        "angular_velocity": zero,
        "accelerometer_bias": zero,
        "gyroscope_bias": zero,
        "gravity": 9.8,
    }
    bad: list[tuple[str, dict[str, Any], str, str]] = [
        ("two angles", {"rpy": [0.0, 0.0]}, "invalid_shape", "rpy"),
        (
            "NaN acceleration",
            {"acceleration_world": [math.nan, 0.0, 0.0]},
            "non_finite",
            "acceleration_world",
        ),
        (
            "infinite rate",
            {"angular_velocity": [0.0, 0.0, math.inf]},
            "non_finite",
            "angular_velocity",
        ),
        (
            "bias of 2 entries",
            {"accelerometer_bias": [0.0, 0.0]},
            "invalid_shape",
            "accelerometer_bias",
        ),
        (
            "gyroscope bias NaN",
            {"gyroscope_bias": [math.nan, 0.0, 0.0]},
            "non_finite",
            "gyroscope_bias",
        ),
        ("negative gravity", {"gravity": -9.8}, "negative", "gravity"),
        ("zero gravity", {"gravity": 0.0}, "negative", "gravity"),
    ]
    for comment, change, flag, arg in bad:
        g.reject(comment, {**base, **change}, flags=[flag], argument=arg)
    return v
