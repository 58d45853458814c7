"""filterpy: the ``ekf`` capability through ``filterpy.kalman.ExtendedKalmanFilter``.

filterpy is a generic EKF: it needs the model. Supplied from the reference (and shown
in the matrix): the motion model ``agvloc.reference.ekf.transition`` (as the filter's
``predict_x``, filterpy's documented hook for a nonlinear transition) and its
Jacobian ``agvloc.reference.ekf.transition_jacobian`` (the filter's ``F``); the two
operations that *are* the model, ``ekf_transition`` and ``ekf_transition_jacobian``,
are delegated. filterpy does the rest: ``predict`` (``P = F P F^T + Q``) and
``update`` (gain, Joseph-form covariance) with ``HJacobian`` the selection matrix of
the measured indices and ``Hx`` the measured entries. The protocol's
``q_convention`` is a convention of the caller: ``rate`` passes ``Q dt`` as filterpy's
``Q``. filterpy has no gate: the adapter reads filterpy's innovation ``y`` and ``S``
and, past the gate, restores the prior (what a user of filterpy writes).

Defaults: ``update``'s ``residual=np.subtract`` and no wrap of the state after the
update, as filterpy ships; tuned: the ``residual`` argument filterpy documents for
angles, wrapping the angle entries (roll, pitch, yaw) of the innovation to
(-pi, pi], and the same wrap of the updated state's angles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from agvloc.conformance.adapters._base import LibraryAdapter
from agvloc.reference import ekf as model

__all__ = ["FilterpyEKFDefaults", "FilterpyEKFTuned"]

N = model.STATE_SIZE
ANGLES = list(model.ANGLE_INDICES)


def _wrap(a: Any) -> Any:
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2.0 * np.pi)


class FilterpyEKFDefaults(LibraryAdapter):
    """``ekf`` through filterpy.kalman.ExtendedKalmanFilter as shipped."""

    name = "filterpy-ekf"
    library = "filterpy"
    capabilities = frozenset({"ekf"})
    delegated = frozenset({"ekf_transition", "ekf_transition_jacobian"})
    model = "agvloc.reference.ekf.transition and transition_jacobian (the motion model and F)"
    wrap_angles = False

    def _filter(self, x: Any, P: Any, m: int = 1) -> ExtendedKalmanFilter:
        f = ExtendedKalmanFilter(dim_x=N, dim_z=m)
        f.x = np.asarray(x, dtype=np.float64).copy()
        f.P = np.asarray(P, dtype=np.float64).copy()
        return f

    def _predict(self, f: ExtendedKalmanFilter, dt: Any, Q: Any, q_convention: Any) -> None:
        dt = float(dt)
        f.F = model.transition_jacobian(f.x, dt)
        f.Q = np.asarray(Q, dtype=np.float64) * (dt if q_convention == "rate" else 1.0)

        def predict_x(u: Any = 0) -> None:
            f.x = model.transition(f.x, dt)

        f.predict_x = predict_x
        f.predict()

    def _residual(self, indices: list[int]) -> Any:
        if not self.wrap_angles:
            return np.subtract
        angle_rows = [j for j, i in enumerate(indices) if i in ANGLES]

        def residual(a: Any, b: Any) -> Any:
            d = np.subtract(a, b)
            d[angle_rows] = _wrap(d[angle_rows])
            return d

        return residual

    def _update(self, f: ExtendedKalmanFilter, z: Any, R: Any, indices: Any, gate: Any) -> dict:
        idx = [int(i) for i in indices]
        H = np.zeros((len(idx), N))
        H[np.arange(len(idx)), idx] = 1.0
        x0, P0 = f.x.copy(), f.P.copy()
        f.update(
            np.asarray(z, dtype=np.float64),
            lambda x: H,
            lambda x: x[idx],
            R=np.asarray(R, dtype=np.float64),
            residual=self._residual(idx),
        )
        y, S = np.asarray(f.y), np.asarray(f.S)
        nis = float(y @ np.linalg.solve(S, y))
        accepted = gate is None or nis < float(gate) ** 2
        if not accepted:
            f.x, f.P = x0, P0
        elif self.wrap_angles:
            f.x[ANGLES] = _wrap(f.x[ANGLES])
        return {"x": f.x, "P": f.P, "innovation": y, "S": S, "nis": nis, "accepted": bool(accepted)}

    def ekf_predict(self, x: Any, P: Any, dt: Any, Q: Any, q_convention: Any) -> dict:
        f = self._filter(x, P)
        self._predict(f, dt, Q, q_convention)
        return {"x": f.x, "P": f.P}

    def ekf_update(self, x: Any, P: Any, z: Any, R: Any, indices: Any, gate: Any) -> dict:
        return self._update(self._filter(x, P, len(indices)), z, R, indices, gate)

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
        f = self._filter(x, P, len(indices))
        self._predict(f, dt, Q, q_convention)
        return self._update(f, z, R, indices, gate)


class FilterpyEKFTuned(FilterpyEKFDefaults):
    """As the defaults, with an angle-wrapping ``residual`` and wrapped state angles."""

    name = "filterpy-ekf-tuned"
    variant = "tuned"
    wrap_angles = True
