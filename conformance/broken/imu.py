"""Broken ``imu`` implementations (thesis 7.3.2)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference.frames import rpy_to_matrix


def _m(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


class PrintedEq72Sign(BrokenReference):
    """Eq 7.2 as printed, a_IMU = R^T (p_ddot - g e3) + b: right for a z-down (NED) world
    only; in REP-103 an accelerometer at rest then reads -g on the up axis."""

    claims = ("imu",)

    def imu_measurement(
        self,
        rpy: Any,
        acceleration_world: Any,
        angular_velocity: Any,
        accelerometer_bias: Any,
        gyroscope_bias: Any,
        gravity: Any,
    ) -> dict:
        good = self.reference(
            "imu_measurement",
            rpy=rpy,
            acceleration_world=acceleration_world,
            angular_velocity=angular_velocity,
            accelerometer_bias=accelerometer_bias,
            gyroscope_bias=gyroscope_bias,
            gravity=gravity,
        )
        R = rpy_to_matrix(_m(rpy))
        f = R.T @ (_m(acceleration_world) - np.array([0.0, 0.0, float(gravity)]))
        return {"accelerometer": f + _m(accelerometer_bias), "gyroscope": good["gyroscope"]}


BROKEN = [
    Broken(
        "agvloc.conformance.broken.imu:PrintedEq72Sign",
        "imu",
        ("7.2-7.3",),
        "eq 7.2's accelerometer sign (z-down world)",
    ),
]
