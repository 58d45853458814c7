"""Broken ``ekf`` implementations (thesis ch. 6): the printed equations where they are wrong,
and plain mistakes of EKF code.

Each is the reference with one step replaced by a plain-numpy version carrying the bug.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference import ekf
from agvloc.reference.frames import rpy_to_matrix


def _m(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _textbook_update(
    x: Any,
    P: Any,
    z: Any,
    R: Any,
    indices: Any,
    gate: Any,
    *,
    wrap_innovation: bool = True,
    transposed_gain: bool = False,
    innovation_at: Any = None,
) -> dict:
    """A dense-H Joseph update whose bugs are switched on by the keywords."""
    x, P, z, R = _m(x), _m(P), _m(z), _m(R)
    idx = [int(i) for i in indices]
    H = np.zeros((len(idx), 15))
    H[np.arange(len(idx)), idx] = 1.0
    lin = x if innovation_at is None else _m(innovation_at)
    nu = z - H @ lin
    if wrap_innovation:
        for j, i in enumerate(idx):
            if i in ekf.ANGLE_INDICES:
                nu[j] = ekf.wrap_angle(nu[j])
    S = H @ P @ H.T + R
    S_inv = np.linalg.inv(S)
    nis = float(nu @ S_inv @ nu)
    if gate is not None and nis >= float(gate) ** 2:
        return {"x": x, "P": P, "innovation": nu, "S": S, "nis": nis, "accepted": False}
    K = P @ H.T @ S_inv
    if transposed_gain and K.shape[0] == K.shape[1]:
        K = K.T  # S^-1 H P: only expressible when the measurement is the whole state
    xn = x + K @ nu
    xn[3:6] = ekf.wrap_angle(xn[3:6])
    A = np.eye(15) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    return {"x": xn, "P": 0.5 * (Pn + Pn.T), "innovation": nu, "S": S, "nis": nis, "accepted": True}


class PrintedEq67PreviousState(BrokenReference):
    """Eq 6.7 as printed: the innovation z - H x uses x(k-1|k-1) instead of x(k|k-1)."""

    claims = ("ekf",)

    def ekf_step(
        self,
        x: Any,
        P: Any,
        dt: Any,
        Q: Any,
        q_convention: Any,
        z: Any,
        R: Any,
        indices: Any,
        gate: Any,
    ) -> dict:
        self.reference(
            "ekf_step",
            x=x,
            P=P,
            dt=dt,
            Q=Q,
            q_convention=q_convention,
            z=z,
            R=R,
            indices=indices,
            gate=gate,
        )  # the input checks
        pred = self.reference("ekf_predict", x=x, P=P, dt=dt, Q=Q, q_convention=q_convention)
        return _textbook_update(pred["x"], pred["P"], z, R, indices, gate, innovation_at=x)


class NoInnovationWrap(BrokenReference):
    """Angles in the innovation are not wrapped: a yaw of pi - e measured as -pi + e
    pulls the state the long way round (nothing in the thesis text says to wrap)."""

    claims = ("ekf",)

    def ekf_update(self, x: Any, P: Any, z: Any, R: Any, indices: Any, gate: Any) -> dict:
        self.reference("ekf_update", x=x, P=P, z=z, R=R, indices=indices, gate=gate)  # checks
        return _textbook_update(x, P, z, R, indices, gate, wrap_innovation=False)

    def ekf_step(
        self,
        x: Any,
        P: Any,
        dt: Any,
        Q: Any,
        q_convention: Any,
        z: Any,
        R: Any,
        indices: Any,
        gate: Any,
    ) -> dict:
        self.reference(
            "ekf_step",
            x=x,
            P=P,
            dt=dt,
            Q=Q,
            q_convention=q_convention,
            z=z,
            R=R,
            indices=indices,
            gate=gate,
        )  # the input checks
        pred = self.reference("ekf_predict", x=x, P=P, dt=dt, Q=Q, q_convention=q_convention)
        return _textbook_update(pred["x"], pred["P"], z, R, indices, gate, wrap_innovation=False)


class RotationForEulerRates(BrokenReference):
    """Eq 6.11 read literally: R_{v,a}^w taken as the rotation matrix R(rpy) instead of the
    Euler-rate matrix, so rpy += R omega dt."""

    claims = ("ekf",)

    def ekf_transition(self, x: Any, dt: Any) -> dict:
        good = self.reference("ekf_transition", x=x, dt=dt)
        xs = _m(x)
        out = _m(good["x"]).copy()
        R = rpy_to_matrix(xs[3:6])
        out[3:6] = ekf.wrap_angle(xs[3:6] + R @ xs[9:12] * float(dt))
        return {"x": out}


class WrongQConvention(BrokenReference):
    """The process noise in the other convention than the case states: Q added per step
    when it is a rate (robot_localization), dt Q when it is per step (eq 6.6)."""

    claims = ("ekf",)

    def ekf_predict(self, x: Any, P: Any, dt: Any, Q: Any, q_convention: Any) -> dict:
        other = {"per_step": "rate", "rate": "per_step"}.get(q_convention, q_convention)
        return self.reference("ekf_predict", x=x, P=P, dt=dt, Q=Q, q_convention=other)

    def ekf_step(
        self,
        x: Any,
        P: Any,
        dt: Any,
        Q: Any,
        q_convention: Any,
        z: Any,
        R: Any,
        indices: Any,
        gate: Any,
    ) -> dict:
        pred = self.ekf_predict(x=x, P=P, dt=dt, Q=Q, q_convention=q_convention)
        return self.reference(
            "ekf_update", x=pred["x"], P=pred["P"], z=z, R=R, indices=indices, gate=gate
        )


class TransposedGain(BrokenReference):
    """A plain mistake: the gain used transposed (S^-1 H P for P H^T S^-1), which only
    type-checks when the measurement is the whole state."""

    claims = ("ekf",)

    def ekf_update(self, x: Any, P: Any, z: Any, R: Any, indices: Any, gate: Any) -> dict:
        self.reference("ekf_update", x=x, P=P, z=z, R=R, indices=indices, gate=gate)  # checks
        return _textbook_update(x, P, z, R, indices, gate, transposed_gain=True)


BROKEN = [
    Broken(
        "agvloc.conformance.broken.ekf:PrintedEq67PreviousState",
        "ekf",
        ("6.5-6.9", "6.7-6.9"),
        "eq 6.7 as printed: innovation at x(k-1|k-1)",
    ),
    Broken(
        "agvloc.conformance.broken.ekf:NoInnovationWrap",
        "ekf",
        ("6.7-6.9", "6.5-6.9"),
        "no angle wrapping of the innovation",
    ),
    Broken(
        "agvloc.conformance.broken.ekf:RotationForEulerRates",
        "ekf",
        ("6.11",),
        "eq 6.11 with a rotation matrix for the Euler-rate matrix",
    ),
    Broken(
        "agvloc.conformance.broken.ekf:WrongQConvention",
        "ekf",
        ("6.5-6.6", "6.5-6.9"),
        "the other process-noise convention than the case states",
    ),
    Broken(
        "agvloc.conformance.broken.ekf:TransposedGain",
        "ekf",
        ("6.7-6.9",),
        "the Kalman gain transposed",
    ),
]
