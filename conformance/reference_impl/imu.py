"""Reference adapter for the ``imu`` capability (thesis 7.3.2, eqs 7.2-7.3, z-up sign)."""

from __future__ import annotations

from typing import Any

from agvloc.reference import imu
from agvloc.reference.validation import as_array

CAPABILITY = "imu"


def _vec3(value: Any, name: str) -> Any:
    return as_array(value, name, (3,), finite=False)


def imu_measurement(
    rpy: Any,
    acceleration_world: Any,
    angular_velocity: Any,
    accelerometer_bias: Any,
    gyroscope_bias: Any,
    gravity: Any,
) -> dict:
    out = imu.imu_measurement(
        _vec3(rpy, "rpy"),
        _vec3(acceleration_world, "acceleration_world"),
        _vec3(angular_velocity, "angular_velocity"),
        accelerometer_bias=_vec3(accelerometer_bias, "accelerometer_bias"),
        gyroscope_bias=_vec3(gyroscope_bias, "gyroscope_bias"),
        gravity=gravity,
    )
    return {"accelerometer": out.accelerometer, "gyroscope": out.gyroscope}
