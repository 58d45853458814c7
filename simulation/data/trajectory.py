"""Vehicle trajectories of the thesis's chapter-8 experiments, sampled with exact derivatives.

Two kinds of motion (Giacomazzo 2020, chapter 8):

- **Stationary** (sections 8.1.1 and 8.2.1, eqs 8.1 and 8.3): the vehicle stands at a fixed
  pose for the whole run.
- **S path** (sections 8.1.2 and 8.2.2, eqs 8.2 and 8.4): from a start pose to an end pose
  with the same heading, with one turn to one side and one back, at a constant speed
  ("v [m/s] = 5"). The thesis prints only the end points, the speed and the turn order;
  the path itself is in its figures, which the text extraction lacks. The path here is the
  simplest one that fits: three straight legs parallel to the axes of the start heading,
  joined by two quarter circles (:class:`SPath`). The middle leg runs on the corridor's
  (indoors) or road's (outdoors) centre line; the radii are chosen so that the path stays in
  the corridor / on the road (``tests/test_simulation_trajectory.py`` checks it against the
  regions of :mod:`agvloc.simulation.data.scenario`).

Every sample carries its exact kinematics (speed, tangential acceleration, curvature), so the
IMU readings (:func:`imu_readings`) come from analytic accelerations and body rates, not
finite differences of positions.

Conventions: SI units; REP-103 world frame (x east, y north, z up); body frame x forward,
y left, z up; roll, pitch, yaw with ``R = Rz(yaw) Ry(pitch) Rx(roll)``; the vehicle stays
level (roll = pitch = 0, a planar simulation as chapter 8 says).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference import ekf
from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.imu import ImuModel, ImuReadings, simulate_imu
from agvloc.reference.validation import as_array, as_positive, as_scalar

__all__ = [
    "SPath",
    "Trajectory",
    "imu_readings",
    "s_path_trajectory",
    "stationary_trajectory",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """A sampled vehicle trajectory.

    Attributes
    ----------
    times:
        (N,) sample times [s], starting at 0, uniformly spaced at the sensor rate.
    positions:
        (N, 3) vehicle origin in the world [m].
    rpy:
        (N, 3) roll, pitch, yaw [rad] (yaw wrapped to (-pi, pi]).
    speed:
        (N,) forward speed [m/s].
    acceleration_world:
        (N, 3) world-frame acceleration of the vehicle origin [m/s^2] (analytic).
    angular_velocity:
        (N, 3) body-frame angular velocity [rad/s] (analytic: ``(0, 0, v kappa)``).
    """

    times: FloatArray
    positions: FloatArray
    rpy: FloatArray
    speed: FloatArray
    acceleration_world: FloatArray
    angular_velocity: FloatArray

    @property
    def duration(self) -> float:
        """Last sample time [s]."""
        return float(self.times[-1])

    def __len__(self) -> int:
        return int(self.times.size)

    def yaw_error(self, yaw: FloatArray) -> FloatArray:
        """``|wrap(yaw - true yaw)|`` [rad] of estimates ``(..., E)`` at this trajectory's
        epochs; NaN where an estimate is not finite (an epoch without a fix, or before settling),
        which :func:`agvloc.reference.ekf.wrap_angle` rightly refuses."""
        est = as_array(yaw, "yaw", finite=False)
        if est.shape[-1:] != (len(self),):
            raise ShapeError("yaw", f"expected (..., {len(self)}) estimates, got {est.shape}")
        d = est - self.rpy[..., 2]
        out = np.full(d.shape, np.nan)
        known = np.isfinite(d)
        out[known] = np.abs(ekf.wrap_angle(d[known]))
        return out


def _sample_times(duration: float, rate_hz: float) -> FloatArray:
    d = as_positive(duration, "duration")
    r = as_positive(rate_hz, "rate_hz")
    n = math.floor(d * r + 1e-9) + 1
    return np.arange(n, dtype=np.float64) / r


def stationary_trajectory(
    position: ArrayLike, rpy: ArrayLike, duration: float, rate_hz: float = 15.0
) -> Trajectory:
    """The vehicle at rest at ``position`` with attitude ``rpy`` for ``duration`` seconds.

    Eqs 8.1 (indoor, (65, 13, 0.35), yaw 0, "about 15 s") and 8.3 (outdoor,
    (-37, -80, 0.35), yaw 1.57, "about 10 s"); sampled at ``rate_hz`` (15 Hz, Tables 7.3 and
    7.5 and section 7.3.2).
    """
    p = as_array(position, "position", (3,))
    a = as_array(rpy, "rpy", (3,))
    t = _sample_times(duration, rate_hz)
    n = t.size
    return Trajectory(
        times=t,
        positions=np.tile(p, (n, 1)),
        rpy=np.tile(a, (n, 1)),
        speed=np.zeros(n),
        acceleration_world=np.zeros((n, 3)),
        angular_velocity=np.zeros((n, 3)),
    )


@dataclass(frozen=True)
class SPath:
    """The geometry of an S path: legs along the start heading, two quarter turns.

    In the *local* frame of the start pose (u along the start heading, v to its left, origin
    at the start):

    1. leg 1 along +u from ``u = 0`` to ``u = middle - r1``;
    2. a quarter circle of radius ``r1`` turning to ``first_turn`` (``+v`` side for
       ``"left"``), ending at ``u = middle`` with heading ``+-v``;
    3. the middle leg along ``+-v`` on the line ``u = middle``;
    4. a quarter circle of radius ``r2`` turning back, ending at ``v = v_end`` with the start
       heading;
    5. leg 3 along +u to the end point.

    ``middle`` is the distance [m] from the start, along the start heading, to the middle
    leg's line (indoors: to the corridor centre line x = 95.6 m, so 25.6 m from x = 70 m).

    The end point must lie on the side of ``first_turn``, at least ``r1 + r2`` to the side,
    and ahead of ``middle + r2``; otherwise :class:`~agvloc.reference.errors.InvalidArgumentError`
    names the offending argument.
    """

    start_xy: tuple[float, float]
    heading: float
    end_xy: tuple[float, float]
    middle: float
    radii: tuple[float, float]
    first_turn: Literal["left", "right"]

    def __post_init__(self) -> None:
        as_array(self.start_xy, "start_xy", (2,))
        as_array(self.end_xy, "end_xy", (2,))
        as_scalar(self.heading, "heading")
        as_scalar(self.middle, "middle")
        r1 = as_positive(self.radii[0], "radii")
        r2 = as_positive(self.radii[1], "radii")
        if self.first_turn not in ("left", "right"):
            raise InvalidArgumentError(
                "first_turn", f"must be 'left' or 'right', got {self.first_turn!r}"
            )
        u_end, v_end = self.end_local()
        side = 1.0 if self.first_turn == "left" else -1.0
        if self.middle - r1 < 0:
            raise InvalidArgumentError(
                "middle", f"{self.middle:g} m leaves no room for the first turn of radius {r1:g} m"
            )
        if side * v_end < r1 + r2:
            raise InvalidArgumentError(
                "end_xy",
                f"lies {v_end:.3f} m to the side; a {self.first_turn} S path with radii "
                f"{r1:g}, {r2:g} m needs at least {r1 + r2:g} m on that side",
            )
        if u_end < self.middle + r2 - 1e-9:
            raise InvalidArgumentError(
                "end_xy",
                f"lies {u_end:.3f} m ahead, before the end of the second turn "
                f"({self.middle + r2:g} m)",
            )

    def end_local(self) -> tuple[float, float]:
        """The end point in the local frame (u ahead, v left) [m]."""
        dx = self.end_xy[0] - self.start_xy[0]
        dy = self.end_xy[1] - self.start_xy[1]
        c, s = math.cos(self.heading), math.sin(self.heading)
        return c * dx + s * dy, -s * dx + c * dy

    def segments(self) -> list[tuple[str, float]]:
        """``(kind, length)`` of the five pieces; kind is ``line``, ``left`` or ``right``."""
        r1, r2 = self.radii
        u_end, v_end = self.end_local()
        side = 1.0 if self.first_turn == "left" else -1.0
        back = "right" if self.first_turn == "left" else "left"
        return [
            ("line", self.middle - r1),
            (self.first_turn, 0.5 * math.pi * r1),
            ("line", side * v_end - r1 - r2),
            (back, 0.5 * math.pi * r2),
            ("line", max(0.0, u_end - self.middle - r2)),
        ]

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(sum(length for _, length in self.segments()))

    def evaluate(self, s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """World ``(x, y)`` (..., 2), heading (...) and signed curvature (...) at arc length ``s``.

        ``s`` is clipped to ``[0, length]``. Curvature is positive for left turns [1/m].
        """
        arc = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        u = np.zeros_like(arc)
        v = np.zeros_like(arc)
        h = np.zeros_like(arc)  # heading relative to the start heading
        k = np.zeros_like(arc)
        start = 0.0
        pu, pv, ph = 0.0, 0.0, 0.0  # pose at the start of the current piece
        for i, (kind, length) in enumerate(self.segments()):
            last = i == 4
            sel = (arc >= start) & ((arc < start + length) | last)
            ds = arc[sel] - start
            if kind == "line":
                u[sel] = pu + ds * math.cos(ph)
                v[sel] = pv + ds * math.sin(ph)
                h[sel] = ph
            else:
                sign = 1.0 if kind == "left" else -1.0
                r = self.radii[0] if i == 1 else self.radii[1]
                a = ds / r
                # centre of the circle to the turning side of the current heading
                cu, cv = pu - sign * r * math.sin(ph), pv + sign * r * math.cos(ph)
                hh = ph + sign * a
                u[sel] = cu + sign * r * np.sin(hh)
                v[sel] = cv - sign * r * np.cos(hh)
                h[sel] = hh
                k[sel] = sign / r
            # advance the piece's end pose
            if kind == "line":
                pu, pv = pu + length * math.cos(ph), pv + length * math.sin(ph)
            else:
                sign = 1.0 if kind == "left" else -1.0
                r = self.radii[0] if i == 1 else self.radii[1]
                cu, cv = pu - sign * r * math.sin(ph), pv + sign * r * math.cos(ph)
                ph = ph + sign * 0.5 * math.pi
                pu, pv = cu + sign * r * math.sin(ph), cv - sign * r * math.cos(ph)
            start += length
        c, sn = math.cos(self.heading), math.sin(self.heading)
        x = self.start_xy[0] + c * u - sn * v
        y = self.start_xy[1] + sn * u + c * v
        return np.stack([x, y], axis=-1), self.heading + h, k


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray(np.pi - np.mod(np.pi - a, 2.0 * np.pi))


def s_path_trajectory(
    path: SPath,
    *,
    speed: float,
    height: float,
    rate_hz: float = 15.0,
    hold_s: float = 0.0,
    ramp_s: float = 1.0,
) -> Trajectory:
    """The vehicle driving ``path`` at ``speed`` [m/s] (5 m/s in eqs 8.2 and 8.4).

    The vehicle stands still for ``hold_s`` seconds (the EKF initialization, see
    :mod:`agvloc.simulation.chapter8.reproduce`), then accelerates uniformly to ``speed`` over
    ``ramp_s`` seconds (0 for a velocity step) and keeps it to the end of the path, where the run
    ends. ``height`` is the constant z of the vehicle origin (0.35 m in chapter 8).
    """
    v = as_positive(speed, "speed")
    hold = as_positive(hold_s, "hold_s", allow_zero=True)
    ramp = as_positive(ramp_s, "ramp_s", allow_zero=True)
    z = as_scalar(height, "height")
    acc = v / ramp if ramp > 0 else 0.0
    ramp_len = 0.5 * v * ramp
    if ramp_len > path.length:
        raise InvalidArgumentError("ramp_s", "the path ends before the vehicle reaches speed")
    duration = hold + ramp + (path.length - ramp_len) / v
    t = _sample_times(duration, rate_hz)
    tau = t - hold
    in_ramp = (tau > 0) & (tau < ramp)
    cruising = tau >= ramp
    s = np.where(in_ramp, 0.5 * acc * tau**2, 0.0)
    s = np.where(cruising, ramp_len + v * (tau - ramp), s)
    spd = np.where(in_ramp, acc * tau, np.where(cruising, v, 0.0))
    a_t = np.where(in_ramp, acc, 0.0)
    s = np.minimum(s, path.length)
    xy, heading, kappa = path.evaluate(s)
    c, sn = np.cos(heading), np.sin(heading)
    a_n = spd**2 * kappa  # centripetal, towards the left for kappa > 0
    acc_world = np.stack([a_t * c - a_n * sn, a_t * sn + a_n * c, np.zeros_like(s)], axis=-1)
    n = t.size
    rpy = np.zeros((n, 3))
    rpy[:, 2] = _wrap(heading)
    omega = np.zeros((n, 3))
    omega[:, 2] = spd * kappa
    positions = np.column_stack([xy, np.full(n, z)])
    return Trajectory(t, positions, rpy, spd, acc_world, omega)


def imu_readings(
    trajectory: Trajectory, model: ImuModel, rng: np.random.Generator | int | None
) -> ImuReadings:
    """Noisy IMU readings at every sample of ``trajectory`` (eqs 7.2-7.3, z-up sign).

    From the trajectory's analytic acceleration and body rates through
    :func:`agvloc.reference.imu.simulate_imu`; the IMU sits at the vehicle origin (section 7.3.2).
    """
    return simulate_imu(
        trajectory.rpy, trajectory.acceleration_world, trajectory.angular_velocity, model, rng
    )
