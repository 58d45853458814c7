"""Outdoor runs of chapter 8.2: RSSI, cut-off, trilateration, then the EKF with the IMU.

One run (:func:`run_outdoor`) simulates a scenario of :mod:`agvloc.simulation.data.scenario` for
several Monte Carlo seeds at once (arrays carry a leading seed axis ``S``), at the 15 Hz of the
Wi-Fi receiver and the IMU (Table 7.5, section 7.3.2):

1. **RSSI** of every transmitter (eq 5.4, :func:`agvloc.reference.rssi.received_power_dbm`) at the
   true distance from the receiver, with log-normal shadowing of 6 dB drawn as Listing B.2
   does (one draw per epoch shared by every transmitter, ``shadowing="per_epoch"``) or per
   link (``"per_link"``). The receiver is at the vehicle origin: Listing B.2 computes the
   RSSI from the vehicle's own pose (``findRssi(msg.position)``) and the thesis never prints
   the cabin offset ``T_r^v`` of eq 5.21.
2. **Cut-off**: only transmitters strictly above the scenario's cut-off are heard (-85 dBm
   stationary, -80 / -75 dBm moving). A fix needs at least 4 heard transmitters (Listing
   B.2 line 20); an epoch with fewer is a *localization failure*, counted by cause.
3. **Trilateration** of the heard ranges (eq 5.5): ``estimator="lls"`` is the thesis's
   linear least squares against the first heard transmitter (eqs 5.9-5.20, Listing B.2), ``"ml"``
   the maximum-likelihood fix of :func:`agvloc.reference.trilateration.trilaterate_ml_batch`. Both
   solve x, y with the known receiver height (every transmitter is at z = 5 m, so z is unobservable;
   the thesis's pseudo-inverse returns the same x, y and z = 5, errata 5.2).
4. **EKF** (:mod:`agvloc.reference.ekf`, robot_localization's model, ``two_d_mode``): Wi-Fi x, y
   and the IMU's yaw, yaw rate and planar accelerations (gravity removed) fused at every
   epoch (the accelerations with the centripetal term removed, see ``_ekf_outdoor``;
   robot_localization fuses them raw, which drifts in turns). The thesis takes the outdoor
   orientation "using only the IMU sensor" (8.2.1); the
   IMU's orientation output is exact (an ideal IMU, sections 6.4.1 and 7.3.2; Gazebo's IMU
   plugin adds its Gaussian noise to rates and accelerations only) and is fused with the
   variance its message reports, ``0.1^2``.

Errors are planar (chapter 8 evaluates x, y and yaw only): position error
``sqrt(dx^2 + dy^2)`` [m], orientation error ``|wrap(yaw_hat - yaw)|`` [rad].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agvloc.reference import ekf, rssi, trilateration
from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.imu import ImuModel, remove_gravity
from agvloc.simulation.data.scenario import MIN_TRANSMITTERS, Scenario
from agvloc.simulation.data.trajectory import Trajectory, imu_readings

__all__ = [
    "OutdoorParams",
    "OutdoorRun",
    "fit_path_loss_exponent",
    "run_outdoor",
    "wifi_fixes",
]

FloatArray = NDArray[np.float64]
Estimator = Literal["lls", "ml"]

#: Gravity of Gazebo's default world [m/s^2] (the thesis's simulator).
GAZEBO_GRAVITY = 9.8


@dataclass(frozen=True)
class OutdoorParams:
    """The parameters of an outdoor run; the ones the thesis does not print say so.

    Attributes
    ----------
    path_loss_exponent:
        ``a`` of eq 5.2. **Not printed**: fitted (:func:`fit_path_loss_exponent`).
    wifi_variance_m2:
        Diagonal of the EKF's Wi-Fi measurement covariance R for (x, y) [m^2]. **Not
        printed** (Listing B.2's ``odom_covariance`` is defined outside the listing):
        set to the variance of the raw fixes' error on the fitting scenario.
    shadowing_std_db, shadowing:
        6 dB and one draw per epoch (Listing B.2 lines 54 and 58); ``"per_link"`` is the
        textbook alternative.
    imu_noise_std:
        0.1, the printed ``N(0.0, 0.1)`` of section 7.3.2 read as a standard deviation on
        rates [rad/s] and accelerations [m/s^2] (:meth:`agvloc.reference.imu.ImuModel.thesis`).
    imu_yaw_variance:
        Variance of the IMU's (exact) yaw output in the EKF [rad^2]: ``imu_noise_std^2``,
        the covariance Gazebo's IMU plugin publishes.
    process_noise:
        EKF Q, a rate (``q_convention="rate"``). **Not printed**: robot_localization's
        default (:data:`agvloc.reference.ekf.ROBOT_LOCALIZATION_PROCESS_NOISE`), the node the
        thesis ran without printing its configuration.
    settling_s:
        EKF initialization time excluded from the EKF statistics. **Not printed outdoors**:
        3 s, the upper end of the "about 2-3 s" of section 8.1.1.
    rate_hz:
        15 Hz, Tables 7.3, 7.5 and section 7.3.2.
    compensate_centripetal:
        Remove ``omega x v`` from the accelerometer before fusing it (default); False fuses
        it raw as robot_localization does (an ablation: it drifts in every turn).
    """

    path_loss_exponent: float
    wifi_variance_m2: tuple[float, float] = (4.0, 4.0)
    shadowing_std_db: float = rssi.THESIS_SHADOWING_SIGMA_DB
    shadowing: rssi.ShadowingMode = "per_epoch"
    imu_noise_std: float = 0.1
    imu_yaw_variance: float = 0.01
    process_noise: FloatArray = field(
        default_factory=lambda: ekf.ROBOT_LOCALIZATION_PROCESS_NOISE.copy()
    )
    settling_s: float = 3.0
    rate_hz: float = 15.0
    compensate_centripetal: bool = True

    def __post_init__(self) -> None:
        lo, hi = 1.0, 8.0
        if not lo <= float(self.path_loss_exponent) <= hi:
            raise InvalidArgumentError(
                "path_loss_exponent", f"must be in [{lo}, {hi}], got {self.path_loss_exponent}"
            )
        if any(not v > 0 for v in self.wifi_variance_m2):
            raise InvalidArgumentError("wifi_variance_m2", "variances must be positive")
        if self.shadowing not in ("per_epoch", "per_link"):
            raise InvalidArgumentError("shadowing", f"unknown mode {self.shadowing!r}")


@dataclass(frozen=True)
class OutdoorRun:
    """The result of :func:`run_outdoor` for ``S`` seeds and ``E`` epochs.

    ``raw`` (S, E, 3) is NaN where the fix failed (``status`` not OK); ``heard`` (S, E) is the
    number of transmitters above the cut-off; ``ekf_xy`` (S, E, 2) and ``ekf_yaw`` (S, E) are
    the filter's estimate after each epoch (NaN before its first fix); ``settled`` (S, E)
    marks the epochs after the initialization time.
    """

    scenario: str
    estimator: Estimator
    seeds: tuple[int, ...]
    trajectory: Trajectory
    raw: FloatArray
    status: NDArray[np.int8]
    heard: NDArray[np.intp]
    ekf_xy: FloatArray
    ekf_yaw: FloatArray
    settled: NDArray[np.bool_]

    @property
    def raw_error(self) -> FloatArray:
        """(S, E) planar error of the raw fixes [m], NaN for failures."""
        d = self.raw[..., :2] - self.trajectory.positions[None, :, :2]
        return np.asarray(np.hypot(d[..., 0], d[..., 1]))

    @property
    def ekf_error(self) -> FloatArray:
        """(S, E) planar EKF error [m], NaN before settling."""
        d = self.ekf_xy - self.trajectory.positions[None, :, :2]
        e = np.hypot(d[..., 0], d[..., 1])
        return np.where(self.settled, e, np.nan)

    @property
    def ekf_yaw_error(self) -> FloatArray:
        """(S, E) absolute EKF yaw error [rad], NaN before settling."""
        e = self.trajectory.yaw_error(self.ekf_yaw)
        return np.where(self.settled, e, np.nan)

    def failures(self) -> dict[str, int]:
        """Failed epochs over all seeds, by cause
        (:class:`agvloc.reference.trilateration.Status`)."""
        out: dict[str, int] = {}
        for s in np.unique(self.status):
            if s != trilateration.Status.OK:
                out[trilateration.Status(int(s)).name] = int(np.sum(self.status == s))
        return out


def _receiver_distances(traj: Trajectory, beacons: FloatArray) -> FloatArray:
    d = traj.positions[:, None, :] - beacons[None, :, :]
    return np.asarray(np.linalg.norm(d, axis=-1))


def wifi_fixes(
    scenario: Scenario,
    trajectory: Trajectory,
    params: OutdoorParams,
    shadowing_db: FloatArray,
    estimator: Estimator,
) -> tuple[FloatArray, NDArray[np.int8], NDArray[np.intp]]:
    """Raw Wi-Fi fixes (steps 1-3 of the module docstring) for given shadowing draws.

    ``shadowing_db`` is (S, E, N). Returns ``(positions (S, E, 3), status (S, E),
    heard (S, E))``; positions are NaN where the status is not OK (fewer than 4 heard
    transmitters is ``TOO_FEW_BEACONS``).
    """
    if scenario.transmitters is None or scenario.rssi_cutoff_dbm is None:
        raise InvalidArgumentError("scenario", f"{scenario.name!r} is not an outdoor scenario")
    beacons = scenario.transmitters
    radio = rssi.thesis_radio()
    dist = _receiver_distances(trajectory, beacons)
    level = rssi.received_power_dbm(
        dist[None, :, :], radio, params.path_loss_exponent, shadowing_db
    )
    readings = rssi.ranges_from_rssi(
        level, radio, params.path_loss_exponent, scenario.rssi_cutoff_dbm, above_reference="use"
    )
    s, e, n = shadowing_db.shape
    usable = readings.usable.reshape(s * e, n)
    ranges = np.where(usable, readings.ranges.reshape(s * e, n), 1.0)
    height = float(trajectory.positions[0, 2])
    if estimator == "lls":
        res = trilateration.trilaterate_lls_batch(
            beacons, ranges, usable, reference="first", known_height=height
        )
    elif estimator == "ml":
        res = trilateration.trilaterate_ml_batch(
            beacons, ranges, usable, known_height=height, noise="log_normal"
        )
    else:
        raise InvalidArgumentError("estimator", f"must be 'lls' or 'ml', got {estimator!r}")
    heard = usable.sum(axis=1)
    status = res.status.copy()
    # Listing B.2 line 20 needs 4 heard transmitters even for the planar fix.
    status[(status == trilateration.Status.OK) & (heard < MIN_TRANSMITTERS)] = (
        trilateration.Status.TOO_FEW_BEACONS
    )
    # NOT_CONVERGED (ML ran out of iterations) is a failed fix too, reported in failures().
    pos = np.where((status == trilateration.Status.OK)[:, None], res.positions, np.nan)
    return (
        pos.reshape(s, e, 3),
        status.reshape(s, e).astype(np.int8),
        heard.reshape(s, e).astype(np.intp),
    )


def _ekf_outdoor(
    trajectory: Trajectory,
    fixes: FloatArray,
    imu_gyro: FloatArray,
    imu_accel: FloatArray,
    params: OutdoorParams,
) -> tuple[FloatArray, FloatArray]:
    """Batched EKF over seeds: returns (S, E, 2) position and (S, E) yaw estimates."""
    n_seeds, n_epochs = fixes.shape[:2]
    dt = 1.0 / params.rate_hz
    Q = np.asarray(params.process_noise, dtype=np.float64)
    x = np.zeros((n_seeds, ekf.STATE_SIZE))
    P = np.broadcast_to(ekf.DEFAULT_INITIAL_COVARIANCE, (n_seeds, 15, 15)).copy()
    started = np.zeros(n_seeds, dtype=bool)
    z2, R2, idx2 = ekf.two_d_pseudo_measurement()
    # IMU message: yaw (exact), yaw rate, planar accelerations; plus the 2D pseudo-measurement
    imu_idx = (5, 11, 12, 13, *idx2)
    var = params.imu_noise_std**2
    R_imu = np.zeros((len(imu_idx), len(imu_idx)))
    R_imu[:4, :4] = np.diag([params.imu_yaw_variance, var, var, var])
    R_imu[4:, 4:] = R2
    R_wifi = np.diag(params.wifi_variance_m2)
    out_xy = np.full((n_seeds, n_epochs, 2), np.nan)
    out_yaw = np.full((n_seeds, n_epochs), np.nan)
    yaw_true = trajectory.rpy[:, 2]
    for k in range(n_epochs):
        if k > 0:
            x, P = ekf.predict(x, P, dt, Q, q_convention="rate", validate=False)
        fix = fixes[:, k, :2]
        ok = np.all(np.isfinite(fix), axis=1)
        # robot_localization copies the first measurement into the state
        new = ok & ~started
        if np.any(new):
            x[new] = 0.0
            x[new, 0:2] = fix[new]
            x[new, 5] = yaw_true[k]
            P[new] = ekf.DEFAULT_INITIAL_COVARIANCE
            P[np.ix_(new, [0, 1], [0, 1])] = R_wifi
            P[new, 5, 5] = params.imu_yaw_variance
            started |= new
        upd = ok & started & ~new
        if np.any(upd):
            res = ekf.update(x[upd], P[upd], fix[upd], R_wifi, (0, 1), validate=False)
            x[upd], P[upd] = res.x, res.P
        if np.any(started):
            # The state's acceleration is the derivative of the *body-frame* velocity (the
            # model of eq 6.11 / robot_localization integrates v += a dt in the body frame),
            # while an accelerometer measures the inertial acceleration, which in a turn adds
            # the centripetal omega x v. Fusing it raw would integrate v^2 kappa into a
            # spurious lateral velocity, so the omega x v term is removed with the measured
            # yaw rate and the prior velocity: a_model = a_imu - omega x v.
            wz = imu_gyro[:, k, 2] if params.compensate_centripetal else np.zeros(n_seeds)
            ax = imu_accel[:, k, 0] + wz * x[:, 7]
            ay = imu_accel[:, k, 1] - wz * x[:, 6]
            z = np.concatenate(
                [
                    np.column_stack(
                        [
                            np.full(n_seeds, yaw_true[k]),
                            imu_gyro[:, k, 2],
                            ax,
                            ay,
                        ]
                    ),
                    np.broadcast_to(z2, (n_seeds, z2.size)),
                ],
                axis=1,
            )
            res = ekf.update(x[started], P[started], z[started], R_imu, imu_idx, validate=False)
            x[started], P[started] = res.x, res.P
        out_xy[started, k] = x[started, 0:2]
        out_yaw[started, k] = x[started, 5]
    return out_xy, out_yaw


def run_outdoor(
    scenario: Scenario,
    params: OutdoorParams,
    seeds: Sequence[int],
    estimator: Estimator = "lls",
    *,
    duration_s: float | None = None,
    ekf_enabled: bool = True,
) -> OutdoorRun:
    """Simulate ``scenario`` for every seed (see the module docstring).

    Each seed drives one ``numpy.random.Generator``: first the shadowing (E, N), then the
    IMU noise; the same seed therefore gives the same draws to both estimators.
    ``duration_s`` shortens a stationary run (quick mode).
    """
    if scenario.environment != "outdoor":
        raise InvalidArgumentError("scenario", f"{scenario.name!r} is not an outdoor scenario")
    if len(seeds) == 0:
        raise InvalidArgumentError("seeds", "needs at least one seed")
    traj = scenario.trajectory(params.rate_hz, duration_s=duration_s)
    assert scenario.transmitters is not None
    n_tx = scenario.transmitters.shape[0]
    model = ImuModel(
        accelerometer_noise_std=params.imu_noise_std,
        gyroscope_noise_std=params.imu_noise_std,
        gravity=GAZEBO_GRAVITY,
        rate_hz=params.rate_hz,
    )
    shadow = np.empty((len(seeds), len(traj), n_tx))
    gyro = np.empty((len(seeds), len(traj), 3))
    accel = np.empty((len(seeds), len(traj), 3))
    for i, seed in enumerate(seeds):
        gen = np.random.default_rng(seed)
        shadow[i] = rssi.draw_shadowing(
            (len(traj), n_tx), params.shadowing_std_db, gen, params.shadowing
        )
        imu = imu_readings(traj, model, gen)
        gyro[i] = imu.gyroscope
        accel[i] = remove_gravity(imu.accelerometer, traj.rpy, gravity=GAZEBO_GRAVITY)
    fixes, status, heard = wifi_fixes(scenario, traj, params, shadow, estimator)
    if ekf_enabled:
        ekf_xy, ekf_yaw = _ekf_outdoor(traj, fixes, gyro, accel, params)
    else:
        ekf_xy = np.full((len(seeds), len(traj), 2), np.nan)
        ekf_yaw = np.full((len(seeds), len(traj)), np.nan)
    settled = np.broadcast_to(traj.times >= params.settling_s, status.shape).copy()
    return OutdoorRun(
        scenario=scenario.name,
        estimator=estimator,
        seeds=tuple(int(s) for s in seeds),
        trajectory=traj,
        raw=fixes,
        status=status,
        heard=heard,
        ekf_xy=ekf_xy,
        ekf_yaw=ekf_yaw,
        settled=settled,
    )


def fit_path_loss_exponent(
    scenario: Scenario,
    target_mean_error_m: float,
    seeds: Sequence[int],
    grid: Sequence[float] | None = None,
    *,
    shadowing: rssi.ShadowingMode = "per_epoch",
    duration_s: float | None = None,
) -> tuple[float, FloatArray, FloatArray]:
    """The exponent ``a`` whose raw LLS mean error on ``scenario`` is nearest the thesis's.

    The method: for each ``a`` of ``grid`` (default 2.0 to 6.0 in steps of 0.05, the range
    section 5.1 gives), run the raw Wi-Fi fixes (no EKF) over ``seeds`` with the same draws
    and take the mean planar error over all fixes; return the ``a`` minimizing
    ``|mean - target|`` together with the grid and the mean errors. Used with Table 8.6's
    "Odometry" row (8 transmitters, 2.8802 m); the other tables check it.
    """
    g = np.arange(2.0, 6.0 + 1e-9, 0.05) if grid is None else np.asarray(grid, dtype=float)
    if g.size == 0:
        raise InvalidArgumentError("grid", "needs at least one exponent")
    means = np.empty(g.size)
    for i, a in enumerate(g):
        p = OutdoorParams(path_loss_exponent=float(a), shadowing=shadowing)
        run = run_outdoor(scenario, p, seeds, "lls", duration_s=duration_s, ekf_enabled=False)
        err = run.raw_error
        means[i] = float(np.nanmean(err)) if np.any(np.isfinite(err)) else np.inf
    best = int(np.argmin(np.abs(means - target_mean_error_m)))
    return float(g[best]), g, means
