"""Vectors of the ``ekf`` capability (thesis ch. 6, robot_localization's 15-state model).

Expected values come from the reference adapter of :mod:`agvloc.reference.ekf`, checked against
oracles that do not use it:

- transition: positions through scipy's ``Rotation.from_euler("xyz")``, Euler-angle rates
  through scipy's rotation kinematics (``R(t + h) = R(t) exp(h [omega]x)``, central
  difference), angles wrapped with ``angle(exp(i a))``;
- Jacobian: central finite differences of the (scipy-checked) transition;
- predict: ``F P F^T + Q_k`` with the finite-difference F, in plain numpy;
- update / step: the textbook EKF correction of :mod:`.oracles`, with a dense selection matrix,
  ``numpy.linalg.inv`` and the Joseph form.

The thesis-shaped cases use the chapter-8 scenarios (``agvloc.fixtures.thesis``: eqs 8.1-8.4),
measurement variances of Tables 8.1-8.5 and the IMU noise of section 7.3.2.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.vectors import VectorFile, oracles
from agvloc.fixtures import thesis
from agvloc.reference import ekf

FLAGS = {
    "thesis_indoor": "the stationary or moving indoor scenario of chapter 8 (eqs 8.1-8.2) with "
    "marker-pose variances of Tables 8.1-8.4",
    "thesis_outdoor": "an outdoor scenario of chapter 8 (eqs 8.3-8.4) with Wi-Fi position "
    "variances of Tables 8.5-8.9",
    "imu": "IMU angular velocity and acceleration (section 7.3.2, noise 0.1)",
    "rl_reference": "robot_localization's own test: vx = 1, vroll = pi/4 for 1 s gives "
    "x = 1, roll = pi/4",
    "hand_worked": "numbers worked out by hand in the comment",
    "euler_rates": "non-zero roll and pitch with body rates: catches a rotation matrix used "
    "for the Euler-rate matrix of eq 6.11",
    "angle_wrap": "an angle crosses +-pi: catches a missing wrap of the state or the innovation",
    "near_singularity": "pitch within 0.1 rad of +-pi/2, where the Euler-rate matrix grows",
    "dt_zero": "dt = 0, which is valid",
    "q_convention": "dt != 1 with Q != 0: per-step and rate conventions give different P",
    "eq67_previous_state": "motion between x(k-1|k-1) and x(k|k-1): catches the printed eq 6.7 "
    "(innovation at x(k-1|k-1))",
    "transposed_gain": "a full-state measurement with P and R that do not commute: catches "
    "L^T = S^-1 H P used as the gain",
    "gate": "Mahalanobis gating (accepted or rejected)",
    "two_d": "robot_localization's two_d_mode pseudo-measurement (zeros, variance 1e-6)",
    "huge_covariance": "covariance entries of 1e10 or more",
    "tiny_covariance": "covariance entries of 1e-10 or less",
    "random": "random valid input (seeded)",
    "invalid_shape": "argument of the wrong shape",
    "non_finite": "NaN or infinity in an argument",
    "negative": "a negative step or threshold",
    "not_psd": "a covariance that is not symmetric positive semi-definite",
    "bad_index": "a measurement index outside the state or repeated",
    "bad_option": "an option value that is not one of the allowed ones",
    "gimbal_lock": "pitch at +-pi/2, where the Euler-rate matrix is singular",
    "singular_innovation": "H P H^T + R singular",
}

RNG_SEED = 611  # chapter 6, eq 6.11
DT = 1.0 / 15.0  # the thesis's sensor rate (Table 7.5, section 7.3.2)
Q_RL = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
#: How far (relative) a gated case's NIS must be from the gate^2: far above rounding (1e-15)
#: and the group's tolerance (1e-9), so every conforming implementation gates it alike.
GATE_MARGIN = 1e-6

# ------------------------------------------------------------------------------- checks


def _close(got: Any, want: Any, atol: float, rtol: float, what: str) -> None:
    g, w = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    if g.shape != w.shape or not np.allclose(g, w, atol=atol, rtol=rtol):
        worst = float(np.max(np.abs(g - w))) if g.shape == w.shape else float("nan")
        raise AssertionError(f"reference disagrees with the oracle on {what} (max diff {worst})")


def _check_update(res: dict[str, Any], want: dict[str, Any], scale: float, what: str) -> None:
    for key in ("x", "P", "innovation", "S"):
        _close(res[key], want[key], 1e-9 * scale, 1e-7, f"{what}: {key}")
    if abs(res["nis"] - want["nis"]) > 1e-7 * max(1.0, want["nis"]):
        raise AssertionError(f"reference disagrees with the oracle on {what}: nis")
    if res["accepted"] != want["accepted"]:
        raise AssertionError(f"reference disagrees with the oracle on {what}: accepted")


def _oracle_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, idx: list[int], gate: float | None
) -> dict[str, Any]:
    """The textbook update, refusing a case whose NIS is too near its gate to decide."""
    want = oracles.ekf_update(x, P, z, R, idx, gate)
    if gate is not None and abs(want["nis"] - gate * gate) <= GATE_MARGIN * gate * gate:
        # Another implementation's NIS differs in the last bits: its gate decision would not be
        # this one's, and the case would test rounding instead of gating.
        raise AssertionError(
            f"NIS {want['nis']} within {GATE_MARGIN:g} (relative) of the gate {gate}^2"
        )
    return want


def _fd_jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    return oracles.fd_jacobian(ekf.transition, x, dt)


# -------------------------------------------------------------------------- states


def _state(
    position: Any = (0.0, 0.0, 0.0),
    rpy: Any = (0.0, 0.0, 0.0),
    v: Any = (0.0, 0.0, 0.0),
    w: Any = (0.0, 0.0, 0.0),
    a: Any = (0.0, 0.0, 0.0),
) -> np.ndarray:
    return np.concatenate([position, rpy, v, w, a]).astype(float)


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(0.0, 1.0, 15)
    x[0:3] *= 30.0
    x[3] = rng.uniform(-3.0, 3.0)
    x[4] = rng.uniform(-1.2, 1.2)
    x[5] = rng.uniform(-3.0, 3.0)
    return x


def _random_cov(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(0.0, 1.0, (n, n))
    P = scale * (A @ A.T / n + 0.2 * np.eye(n))
    return 0.5 * (P + P.T)


def _scenarios() -> dict[str, Any]:
    return thesis.scenarios()


def _variances() -> dict[str, float]:
    """Per-axis measurement variances from the chapter-8 tables (odometry rows).

    The tables give the variance of the position error magnitude (m^2, printed "[m]") and
    of the yaw error (rad^2); it is split equally over x and y here.
    """
    t = thesis.result_tables()
    pos_in = t["8.1"].rows["odometry"]
    yaw_in = t["8.2"].rows["odometry"]
    pos_out = t["8.5"].rows["odometry"]
    assert pos_in is not None and yaw_in is not None and pos_out is not None
    return {
        "indoor_xy": pos_in.variance / 2.0,
        "indoor_yaw": yaw_in.variance,
        "outdoor_xy": pos_out.variance / 2.0,
        "imu": thesis.imu_spec().noise_parameter ** 2,  # 0.1 read as a standard deviation
    }


# -------------------------------------------------------------------------- groups


def _transition(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "ekf_transition",
        "x_k = f(x_{k-1}, dt), robot_localization's discrete map of eq 6.11",
        "scipy Rotation.from_euler('xyz') for positions, scipy rotation kinematics "
        "(central difference of R exp(h [w]x)) for Euler-angle rates",
        atol=1e-9,
        rtol=1e-9,
    )
    sc = _scenarios()
    cases: list[tuple[str, np.ndarray, float, list[str]]] = [
        (
            "robot_localization: vx = 1, vroll = pi/4, 1 s -> x = 1, roll = pi/4",
            _state(v=(1, 0, 0), w=(math.pi / 4, 0, 0)),
            1.0,
            ["rl_reference"],
        ),
        (
            "yaw 90 deg, vx = 2, ax = 1, 0.5 s: y += 2*0.5 + 0.5*1*0.25 = 1.125",
            _state(rpy=(0, 0, math.pi / 2), v=(2, 0, 0), a=(1, 0, 0)),
            0.5,
            ["hand_worked"],
        ),
        (
            "indoor stationary (eq 8.1): nothing moves",
            _state(position=sc["indoor_stationary"].start_position),
            DT,
            ["thesis_indoor"],
        ),
        (
            "indoor moving (eq 8.2): 5 m/s forward, turning at 0.3 rad/s",
            _state(position=sc["indoor_moving"].start_position, v=(5, 0, 0), w=(0, 0, 0.3)),
            DT,
            ["thesis_indoor"],
        ),
        (
            "outdoor moving (eq 8.4): yaw 1.57, 5 m/s, braking 1 m/s^2",
            _state(
                position=sc["outdoor_moving_80"].start_position,
                rpy=sc["outdoor_moving_80"].start_orientation,
                v=(5, 0, 0),
                a=(-1, 0, 0),
            ),
            DT,
            ["thesis_outdoor"],
        ),
        (
            "roll 0.4, pitch 0.6 with all body rates",
            _state(rpy=(0.4, 0.6, -1.0), v=(1, 0.5, 0.1), w=(0.3, -0.2, 0.5)),
            0.2,
            ["euler_rates"],
        ),
        (
            "roll -1.2, pitch -0.9, rates on pitch and yaw only",
            _state(rpy=(-1.2, -0.9, 2.0), w=(0.0, 0.4, 0.7)),
            0.1,
            ["euler_rates"],
        ),
        (
            "yaw pi - 0.01 turning +0.3 rad/s for 0.2 s: yaw -pi + 0.05",
            _state(rpy=(0, 0, math.pi - 0.01), w=(0, 0, 0.3)),
            0.2,
            ["angle_wrap"],
        ),
        (
            "roll -pi + 0.02 rolling -0.5 rad/s for 0.1 s",
            _state(rpy=(-math.pi + 0.02, 0.1, 0.0), w=(-0.5, 0, 0)),
            0.1,
            ["angle_wrap"],
        ),
        (
            "pitch pi/2 - 0.05 with roll and yaw rates",
            _state(rpy=(0.3, math.pi / 2 - 0.05, 0.2), w=(0.1, 0.05, 0.2)),
            0.01,
            ["near_singularity", "euler_rates"],
        ),
        (
            "pitch -(pi/2 - 0.08) with rates",
            _state(rpy=(-0.5, -math.pi / 2 + 0.08, 1.0), w=(0.2, 0.1, -0.1)),
            0.02,
            ["near_singularity", "euler_rates"],
        ),
        (
            "dt = 0 returns the state",
            _state(position=(1, 2, 3), rpy=(0.1, 0.2, 0.3), v=(1, 1, 1), w=(1, 1, 1)),
            0.0,
            ["dt_zero"],
        ),
    ]
    for i in range(6):
        cases.append(
            (
                f"random #{i}",
                _random_state(rng),
                float(rng.uniform(0.01, 0.5)),
                ["random", "euler_rates"],
            )
        )
    for comment, x, dt, flags in cases:
        got = np.asarray(g.expect(comment, {"x": x, "dt": dt}, flags=flags)["x"])
        _close(got, oracles.ekf_transition(x, dt), 1e-6, 1e-7, comment)
        if np.any(np.abs(np.abs(got[3:6]) - math.pi) < 1e-6):
            raise AssertionError(f"{comment}: an angle within 1e-6 of +-pi is ambiguous")
    invalid = "invalid_argument"
    for comment, args, flag, kind, arg in [
        ("negative dt", {"x": _state(), "dt": -0.1}, "negative", invalid, "dt"),
        ("NaN dt", {"x": _state(), "dt": math.nan}, "non_finite", invalid, "dt"),
        ("infinite dt", {"x": _state(), "dt": math.inf}, "non_finite", invalid, "dt"),
        ("14-entry state", {"x": np.zeros(14), "dt": 0.1}, "invalid_shape", invalid, "x"),
        (
            "a batch of two states",
            {"x": np.zeros((2, 15)), "dt": 0.1},
            "invalid_shape",
            invalid,
            "x",
        ),
        (
            "NaN in the state",
            {"x": _state(v=(math.nan, 0, 0)), "dt": 0.1},
            "non_finite",
            invalid,
            "x",
        ),
        (
            "pitch exactly pi/2",
            {"x": _state(rpy=(0, math.pi / 2, 0)), "dt": 0.1},
            "gimbal_lock",
            "degenerate_geometry",
            "x",
        ),
    ]:
        g.reject(comment, args, flags=[flag], argument=arg, kind=kind)


def _jacobian(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "ekf_transition_jacobian",
        "F = df/dx of the eq 6.11 map, exact",
        "central finite differences (eps 1e-6) of the scipy-checked transition",
        atol=1e-9,
        rtol=1e-9,
    )
    cases: list[tuple[str, np.ndarray, float, list[str]]] = [
        (
            "robot_localization's case",
            _state(v=(1, 0, 0), w=(math.pi / 4, 0, 0)),
            1.0,
            ["rl_reference"],
        ),
        (
            "roll 0.4, pitch 0.6 with all body rates and accelerations",
            _state(rpy=(0.4, 0.6, -1.0), v=(1, 0.5, 0.1), w=(0.3, -0.2, 0.5), a=(0.2, 0.1, 0.0)),
            0.2,
            ["euler_rates"],
        ),
        (
            "pitch pi/2 - 0.05",
            _state(rpy=(0.3, math.pi / 2 - 0.05, 0.2), w=(0.1, 0.05, 0.2)),
            0.01,
            ["near_singularity"],
        ),
        ("dt = 0: the identity", _state(rpy=(0.1, 0.2, 0.3), v=(1, 2, 3)), 0.0, ["dt_zero"]),
    ]
    for i in range(4):
        cases.append(
            (f"random #{i}", _random_state(rng), float(rng.uniform(0.01, 0.5)), ["random"])
        )
    for comment, x, dt, flags in cases:
        F = np.asarray(g.expect(comment, {"x": x, "dt": dt}, flags=flags)["F"])
        fd = _fd_jacobian(x, dt)
        _close(F, fd, 1e-6 * max(1.0, float(np.max(np.abs(F)))), 0.0, comment)
    g.reject("negative dt", {"x": _state(), "dt": -1.0}, flags=["negative"], argument="dt")
    g.reject(
        "3-entry state", {"x": [0.0, 0.0, 0.0], "dt": 0.1}, flags=["invalid_shape"], argument="x"
    )


def _predict(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "ekf_predict",
        "x = f(x, dt), P = F P F^T + Q_k (Q_k = Q per step, or dt Q as a rate)",
        "F P F^T + Q_k in numpy with F from finite differences; x from the scipy oracle",
        atol=1e-9,
        rtol=1e-9,
    )
    sc = _scenarios()
    P_rl = ekf.DEFAULT_INITIAL_COVARIANCE
    P_mid = _random_cov(rng, 15, 0.05)
    moving = _state(position=sc["indoor_moving"].start_position, v=(5, 0, 0), w=(0, 0, 0.3))
    cases: list[tuple[str, np.ndarray, np.ndarray, float, np.ndarray, str, list[str]]] = [
        (
            "indoor stationary (eq 8.1), robot_localization's P0 and Q, rate",
            _state(position=sc["indoor_stationary"].start_position),
            P_rl,
            DT,
            Q_RL,
            "rate",
            ["thesis_indoor", "q_convention"],
        ),
        (
            "indoor stationary (eq 8.1), robot_localization's P0 and Q, per step",
            _state(position=sc["indoor_stationary"].start_position),
            P_rl,
            DT,
            Q_RL,
            "per_step",
            ["thesis_indoor", "q_convention"],
        ),
        (
            "indoor moving (eq 8.2), rate",
            moving,
            P_mid,
            DT,
            Q_RL,
            "rate",
            ["thesis_indoor", "q_convention"],
        ),
        (
            "indoor moving (eq 8.2), per step",
            moving,
            P_mid,
            DT,
            Q_RL,
            "per_step",
            ["thesis_indoor", "q_convention"],
        ),
        (
            "outdoor stationary (eq 8.3), 0.5 s without a measurement, rate",
            _state(
                position=sc["outdoor_stationary_8"].start_position,
                rpy=sc["outdoor_stationary_8"].start_orientation,
            ),
            P_mid,
            0.5,
            Q_RL,
            "rate",
            ["thesis_outdoor", "q_convention"],
        ),
        (
            "euler rates, per step",
            _state(rpy=(0.4, 0.6, -1.0), v=(1, 0.5, 0.1), w=(0.3, -0.2, 0.5)),
            P_mid,
            0.2,
            0.1 * Q_RL,
            "per_step",
            ["euler_rates", "q_convention"],
        ),
        (
            "yaw across pi, rate",
            _state(rpy=(0, 0, math.pi - 0.01), w=(0, 0, 0.3)),
            P_mid,
            0.2,
            Q_RL,
            "rate",
            ["angle_wrap", "q_convention"],
        ),
        (
            "pitch pi/2 - 0.05, rate",
            _state(rpy=(0.3, math.pi / 2 - 0.05, 0.2), w=(0.1, 0.05, 0.2)),
            P_mid,
            0.01,
            Q_RL,
            "rate",
            ["near_singularity", "q_convention"],
        ),
        ("dt = 0, rate: nothing changes", moving, P_mid, 0.0, Q_RL, "rate", ["dt_zero"]),
        ("dt = 0, per step: P + Q", moving, P_mid, 0.0, Q_RL, "per_step", ["dt_zero"]),
        (
            "huge P (1e10 I)",
            moving,
            1e10 * np.eye(15),
            DT,
            Q_RL,
            "rate",
            ["huge_covariance", "q_convention"],
        ),
        (
            "tiny P (1e-12 I) and Q (1e-12 I)",
            moving,
            1e-12 * np.eye(15),
            DT,
            1e-12 * np.eye(15),
            "per_step",
            ["tiny_covariance"],
        ),
    ]
    for i in range(4):
        conv = "rate" if i % 2 else "per_step"
        cases.append(
            (
                f"random #{i}, {conv}",
                _random_state(rng),
                _random_cov(rng, 15, 0.1),
                float(rng.uniform(0.02, 0.5)),
                _random_cov(rng, 15, 0.01),
                conv,
                ["random", "q_convention"],
            )
        )
    for comment, x, P, dt, Q, conv, flags in cases:
        args = {"x": x, "P": P, "dt": dt, "Q": Q, "q_convention": conv}
        got = g.expect(comment, args, flags=flags)
        xp, Pp = np.asarray(got["x"]), np.asarray(got["P"])
        F = _fd_jacobian(x, dt)
        Q_k = Q if conv == "per_step" else dt * Q
        want = F @ P @ F.T + Q_k
        _close(Pp, want, 1e-6 * float(np.max(np.abs(want))), 1e-6, comment)
        _close(xp, oracles.ekf_transition(x, dt), 1e-6, 1e-7, comment)
        if "q_convention" in flags:
            other = F @ P @ F.T + (dt * Q if conv == "per_step" else Q)
            if np.allclose(other, Pp, atol=1e-9, rtol=1e-9):
                raise AssertionError(f"{comment}: does not separate the conventions")
    asym = np.eye(15)
    asym[0, 1] = 0.5
    neg = np.eye(15)
    neg[5, 5] = -0.1
    base = {"x": _state(), "P": np.eye(15), "dt": 0.1, "Q": Q_RL, "q_convention": "rate"}
    invalid = "invalid_argument"
    bad: list[tuple[str, dict[str, Any], str, str, str]] = [
        ("negative dt", {"dt": -0.1}, "negative", invalid, "dt"),
        ("NaN dt", {"dt": math.nan}, "non_finite", invalid, "dt"),
        ("asymmetric P", {"P": asym}, "not_psd", invalid, "P"),
        ("P with a negative variance", {"P": neg}, "not_psd", invalid, "P"),
        ("Q with a negative variance", {"Q": neg}, "not_psd", invalid, "Q"),
        ("asymmetric Q", {"Q": asym}, "not_psd", invalid, "Q"),
        ("P of 14 x 14", {"P": np.eye(14)}, "invalid_shape", invalid, "P"),
        ("NaN in P", {"P": np.where(np.eye(15) > 0, math.nan, 0.0)}, "non_finite", invalid, "P"),
        (
            "unknown q_convention",
            {"q_convention": "continuous"},
            "bad_option",
            invalid,
            "q_convention",
        ),
        (
            "pitch exactly -pi/2",
            {"x": _state(rpy=(0, -math.pi / 2, 0))},
            "gimbal_lock",
            "degenerate_geometry",
            "x",
        ),
    ]
    for comment, change, flag, kind, arg in bad:
        g.reject(comment, {**base, **change}, flags=[flag], argument=arg, kind=kind)


def _update_cases(rng: np.random.Generator) -> list[tuple[str, dict[str, Any], list[str]]]:
    sc = _scenarios()
    var = _variances()
    pose = list(ekf.MEASUREMENT_INDICES["marker_pose"])
    wifi = list(ekf.MEASUREMENT_INDICES["wifi_position"])
    imu_idx = list(ekf.MEASUREMENT_INDICES["imu"])
    x_in = _state(position=sc["indoor_stationary"].start_position)
    _, P_in = ekf.predict(x_in, 0.05 * np.eye(15), DT, Q_RL, q_convention="rate")
    R_pose = np.diag([var["indoor_xy"], var["indoor_xy"], 1e-4, 1e-4, 1e-4, var["indoor_yaw"]])
    x_out = _state(
        position=sc["outdoor_stationary_8"].start_position,
        rpy=sc["outdoor_stationary_8"].start_orientation,
    )
    R_wifi = np.diag([var["outdoor_xy"], var["outdoor_xy"], 1.0])
    P_rand = _random_cov(rng, 15, 0.1)
    full = list(range(15))
    cases: list[tuple[str, dict[str, Any], list[str]]] = [
        (
            "stationary indoor marker pose (eq 8.1; x in 64.67..65.39, y in 12.72..13.77)",
            {
                "x": x_in,
                "P": P_in,
                "z": [65.2, 13.3, 0.35, 0.0, 0.0, 0.01],
                "R": R_pose,
                "indices": pose,
                "gate": None,
            },
            ["thesis_indoor"],
        ),
        (
            "stationary outdoor Wi-Fi position (eq 8.3, 8 transmitters)",
            {
                "x": x_out,
                "P": P_in,
                "z": [-36.2, -80.9, 0.35],
                "R": R_wifi,
                "indices": wifi,
                "gate": None,
            },
            ["thesis_outdoor"],
        ),
        (
            "IMU rates and accelerations (section 7.3.2)",
            {
                "x": x_in,
                "P": P_rand,
                "z": [0.0, 0.0, 0.1, 0.2, 0.0, 0.0],
                "R": var["imu"] * np.eye(6),
                "indices": imu_idx,
                "gate": None,
            },
            ["imu"],
        ),
        (
            "hand-worked: P_xx = 4, R = 1, z = 5: gain 0.8, x = 4, P_xx = 0.8, nis = 5",
            {
                "x": _state(),
                "P": np.diag([4.0] + [1.0] * 14),
                "z": [5.0],
                "R": [[1.0]],
                "indices": [0],
                "gate": None,
            },
            ["hand_worked"],
        ),
        (
            "yaw pi - 0.02 measured -pi + 0.03: innovation +0.05",
            {
                "x": _state(rpy=(0, 0, math.pi - 0.02)),
                "P": 0.1 * np.eye(15),
                "z": [1.0, 2.0, 0.0, 0.0, 0.0, -math.pi + 0.03],
                "R": 0.05 * np.eye(6),
                "indices": pose,
                "gate": None,
            },
            ["angle_wrap"],
        ),
        (
            "roll -pi + 0.01 measured pi - 0.01 alone",
            {
                "x": _state(rpy=(-math.pi + 0.01, 0, 0)),
                "P": 0.1 * np.eye(15),
                "z": [math.pi - 0.01],
                "R": [[0.01]],
                "indices": [3],
                "gate": None,
            },
            ["angle_wrap"],
        ),
        (
            "full-state measurement, P and R that do not commute",
            {
                "x": _random_state(rng),
                "P": P_rand,
                "z": _random_state(rng) * 0.01,
                "R": _random_cov(rng, 15, 0.05),
                "indices": full,
                "gate": None,
            },
            ["transposed_gain"],
        ),
        (
            "gate 3: a measurement 20 sigma away is rejected",
            {
                "x": _state(),
                "P": np.eye(15),
                "z": [20.0 * math.sqrt(2.0)],
                "R": [[1.0]],
                "indices": [0],
                "gate": 3.0,
            },
            ["gate"],
        ),
        (
            "gate 3: a measurement 1 sigma away is accepted",
            {
                "x": _state(),
                "P": np.eye(15),
                "z": [math.sqrt(2.0)],
                "R": [[1.0]],
                "indices": [0],
                "gate": 3.0,
            },
            ["gate"],
        ),
        (
            "two_d_mode pseudo-measurement on a tilted, climbing state",
            {
                "x": _state(position=(1, 2, 0.5), rpy=(0.1, -0.1, 1.0), v=(1, 0, 0.2)),
                "P": P_rand,
                "z": np.zeros(7),
                "R": ekf.TWO_D_VARIANCE * np.eye(7),
                "indices": list(ekf.TWO_D_INDICES),
                "gate": None,
            },
            ["two_d"],
        ),
        (
            "huge measurement variance (1e12): almost nothing changes",
            {
                "x": x_out,
                "P": P_rand,
                "z": [0.0, 0.0, 0.0],
                "R": 1e12 * np.eye(3),
                "indices": wifi,
                "gate": None,
            },
            ["huge_covariance"],
        ),
        (
            "tiny P (1e-12 I): the measurement barely moves the state",
            {
                "x": x_in,
                "P": 1e-12 * np.eye(15),
                "z": [65.5, 13.0, 0.35],
                "R": R_wifi,
                "indices": wifi,
                "gate": None,
            },
            ["tiny_covariance"],
        ),
    ]
    for i in range(4):
        m = int(rng.integers(1, 8))
        idx = sorted(rng.choice(15, size=m, replace=False).tolist())
        x = _random_state(rng)
        z = x[idx] + rng.normal(0.0, 0.3, m)
        cases.append(
            (
                f"random #{i} ({m} entries)",
                {
                    "x": x,
                    "P": _random_cov(rng, 15, 0.1),
                    "z": z,
                    "R": _random_cov(rng, m, 0.05),
                    "indices": idx,
                    "gate": None,
                },
                ["random"],
            )
        )
    return cases


def _update(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "ekf_update",
        "Joseph-form EKF update of a state subset, angle innovations wrapped",
        "the textbook update with a dense H and numpy.linalg.inv, written in the generator",
        atol=1e-9,
        rtol=1e-9,
    )
    for comment, args, flags in _update_cases(rng):
        a: dict[str, Any] = {
            k: (np.asarray(val, dtype=float) if k not in ("indices", "gate") else val)
            for k, val in args.items()
        }
        res = g.expect(comment, args, flags=flags)
        want = _oracle_update(a["x"], a["P"], a["z"], a["R"], a["indices"], a["gate"])
        _check_update(res, want, max(1.0, float(np.max(np.abs(a["P"])))), comment)

    big = v.group(
        "ekf_update",
        "Joseph-form update with a huge prior (1e10): P loses about 1e-6 relative precision",
        "the textbook update with a dense H and numpy.linalg.inv, written in the generator",
        atol=1e-6,
        rtol=1e-4,
    )
    x = _state(position=(65.0, 13.0, 0.35))
    args = {
        "x": x,
        "P": 1e10 * np.eye(15),
        "z": [65.2, 13.3, 0.35],
        "R": 0.05 * np.eye(3),
        "indices": [0, 1, 2],
        "gate": None,
    }
    res = big.expect(
        "huge prior (1e10 I): the state jumps to the measurement", args, flags=["huge_covariance"]
    )
    want = _oracle_update(
        x, 1e10 * np.eye(15), np.array(args["z"]), 0.05 * np.eye(3), [0, 1, 2], None
    )
    _close(res["x"], want["x"], 1e-6, 1e-9, "huge prior x")
    _close(res["P"], want["P"], 1e-6, 1e-4, "huge prior P")

    base = {
        "x": _state(),
        "P": np.eye(15),
        "z": [1.0, 2.0, 3.0],
        "R": np.eye(3),
        "indices": [0, 1, 2],
        "gate": None,
    }
    P_zero = np.eye(15)
    P_zero[0, 0] = 0.0
    asym = np.eye(3)
    asym[0, 1] = 0.3
    neg = np.eye(15)
    neg[2, 2] = -1.0
    invalid = "invalid_argument"
    bad: list[tuple[str, dict[str, Any], str, str, str]] = [
        (
            "NaN in z (rejected, not dropped)",
            {"z": [1.0, math.nan, 3.0]},
            "non_finite",
            invalid,
            "z",
        ),
        ("index 15, outside the state", {"indices": [0, 1, 15]}, "bad_index", invalid, "indices"),
        ("negative index", {"indices": [-1, 0, 1]}, "bad_index", invalid, "indices"),
        ("repeated index", {"indices": [0, 0, 1]}, "bad_index", invalid, "indices"),
        ("z shorter than indices", {"z": [1.0, 2.0]}, "invalid_shape", invalid, "z"),
        ("R of 2 x 2 for 3 entries", {"R": np.eye(2)}, "invalid_shape", invalid, "R"),
        ("asymmetric R", {"R": asym}, "not_psd", invalid, "R"),
        ("P with a negative variance", {"P": neg}, "not_psd", invalid, "P"),
        ("NaN in x", {"x": _state(position=(math.nan, 0, 0))}, "non_finite", invalid, "x"),
        ("negative gate", {"gate": -1.0}, "negative", invalid, "gate"),
        (
            "zero prior variance and zero R on x: S singular",
            {"P": P_zero, "z": [1.0], "R": [[0.0]], "indices": [0]},
            "singular_innovation",
            "degenerate_geometry",
            "R",
        ),
    ]
    for comment, change, flag, kind, arg in bad:
        g.reject(comment, {**base, **change}, flags=[flag], argument=arg, kind=kind)


def _step(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "ekf_step",
        "predict then update; the innovation is taken at the predicted state x(k|k-1)",
        "the numpy predict (finite-difference F) and textbook update of this generator",
        atol=1e-9,
        rtol=1e-9,
    )
    sc = _scenarios()
    var = _variances()
    start = sc["outdoor_moving_80"]
    x_out = _state(
        position=start.start_position,
        rpy=start.start_orientation,
        v=(start.speed_m_s, 0, 0),
        w=(0, 0, 0.1),
    )
    x_in = _state(position=sc["indoor_moving"].start_position, v=(5, 0, 0), w=(0, 0, -0.2))
    P0 = _random_cov(rng, 15, 0.05)
    R_wifi = np.diag([var["outdoor_xy"], var["outdoor_xy"], 1.0])
    R_pose = np.diag([var["indoor_xy"], var["indoor_xy"], 1e-4, 1e-4, 1e-4, var["indoor_yaw"]])
    cases: list[tuple[str, dict[str, Any], list[str]]] = [
        (
            "outdoor moving (eq 8.4) at 5 m/s: Wi-Fi fix after 0.4 s",
            {
                "x": x_out,
                "P": P0,
                "dt": 0.4,
                "Q": Q_RL,
                "q_convention": "rate",
                "z": [-36.9, -77.8, 0.35],
                "R": R_wifi,
                "indices": [0, 1, 2],
                "gate": None,
            },
            ["thesis_outdoor", "eq67_previous_state", "q_convention"],
        ),
        (
            "outdoor moving: IMU after one 15 Hz step",
            {
                "x": x_out,
                "P": P0,
                "dt": DT,
                "Q": Q_RL,
                "q_convention": "per_step",
                "z": [0.0, 0.0, 0.12, 0.3, 0.5, 0.0],
                "R": var["imu"] * np.eye(6),
                "indices": list(range(9, 15)),
                "gate": None,
            },
            ["imu", "thesis_outdoor"],
        ),
        (
            "indoor moving (eq 8.2): marker pose after 0.2 s",
            {
                "x": x_in,
                "P": P0,
                "dt": 0.2,
                "Q": Q_RL,
                "q_convention": "rate",
                "z": [71.0, 12.9, 0.35, 0.0, 0.0, -0.04],
                "R": R_pose,
                "indices": list(range(6)),
                "gate": None,
            },
            ["thesis_indoor", "eq67_previous_state", "q_convention"],
        ),
        (
            "turning across pi: yaw pi - 0.05 at 0.5 rad/s, pose after 0.2 s",
            {
                "x": _state(rpy=(0, 0, math.pi - 0.05), v=(2, 0, 0), w=(0, 0, 0.5)),
                "P": P0,
                "dt": 0.2,
                "Q": Q_RL,
                "q_convention": "rate",
                "z": [0.4, 0.0, 0.0, 0.0, 0.0, -math.pi + 0.06],
                "R": 0.01 * np.eye(6),
                "indices": list(range(6)),
                "gate": None,
            },
            ["angle_wrap", "eq67_previous_state", "q_convention"],
        ),
        (
            "gated Wi-Fi outlier 30 m away after 0.1 s",
            {
                "x": x_out,
                "P": P0,
                "dt": 0.1,
                "Q": Q_RL,
                "q_convention": "rate",
                "z": [-7.0, -80.0, 0.35],
                "R": R_wifi,
                "indices": [0, 1, 2],
                "gate": 3.0,
            },
            ["gate", "thesis_outdoor"],
        ),
    ]
    for comment, args, flags in cases:
        a: dict[str, Any] = {
            k: (
                np.asarray(val, dtype=float)
                if k not in ("indices", "gate", "q_convention")
                else val
            )
            for k, val in args.items()
        }
        dt = float(a["dt"])
        res = g.expect(comment, args, flags=flags)
        F = _fd_jacobian(a["x"], dt)
        Q_k = a["Q"] if a["q_convention"] == "per_step" else dt * a["Q"]
        x_o, P_o = oracles.ekf_transition(a["x"], dt), F @ a["P"] @ F.T + Q_k
        want = _oracle_update(x_o, P_o, a["z"], a["R"], a["indices"], a["gate"])
        for key in ("x", "P"):
            _close(res[key], want[key], 1e-6, 1e-6, f"{comment}: {key}")
        if "eq67_previous_state" in flags:
            wrong = _oracle_update(a["x"], P_o, a["z"], a["R"], a["indices"], a["gate"])
            if np.allclose(wrong["x"], res["x"], atol=1e-6):
                raise AssertionError(f"{comment}: does not catch the printed eq 6.7")
    g.reject(
        "negative dt",
        {
            "x": x_out,
            "P": P0,
            "dt": -0.1,
            "Q": Q_RL,
            "q_convention": "rate",
            "z": [0.0, 0.0, 0.0],
            "R": np.eye(3),
            "indices": [0, 1, 2],
            "gate": None,
        },
        flags=["negative"],
        argument="dt",
    )


def generate() -> VectorFile:
    v = VectorFile(
        family="ekf",
        capability="ekf",
        flags=FLAGS,
        header=[
            "The 15-state EKF of thesis chapter 6 as robot_localization runs it (eqs 6.5-6.11).",
            "State (x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az): "
            "position and orientation in the world (REP-103, R = Rz Ry Rx), velocities, rates "
            "and accelerations in the body frame; SI units; angles in (-pi, pi].",
            "Expected values from agvloc.reference.ekf, each checked against an oracle that "
            "does not use it (scipy rotations, finite differences, a textbook numpy EKF).",
        ],
    )
    rng = np.random.default_rng(RNG_SEED)
    _transition(v, rng)
    _jacobian(v, rng)
    _predict(v, rng)
    _update(v, rng)
    _step(v, rng)
    return v
