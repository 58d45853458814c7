"""Reference adapter for the ``ekf`` capability (thesis ch. 6, robot_localization's model).

The protocol's EKF operations take one filter: a state (15,), covariances (15, 15), a
measurement (m,) with its covariance (m, m) and the measured state indices. Batches of
filters are a feature of the Python API (:mod:`agvloc.reference.ekf`), not of the contract.

The engines of :class:`agvloc.reference.ekf.BatchFilter` are held to the same contract by the
adapters at the end (:class:`BatchFilterEKF` and its subclasses, one per backend): a bank
of one filter per call. The tests run the ``ekf`` suite on each engine this machine has;
by hand, ``bin/conformance --impl agvloc.conformance.reference_impl.ekf:NativeBatchFilter
--capability ekf``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc import reference
from agvloc.conformance.implementation import Adapter, Rejected
from agvloc.reference import ekf
from agvloc.reference.errors import LocalizationError
from agvloc.reference.validation import as_array

CAPABILITY = "ekf"


def _state(value: Any, name: str = "x") -> Any:
    return as_array(value, name, (ekf.STATE_SIZE,), finite=False)


def _cov(value: Any, name: str) -> Any:
    return as_array(value, name, (ekf.STATE_SIZE, ekf.STATE_SIZE), finite=False)


def _measurement(z: Any, R: Any) -> tuple[Any, Any]:
    # One measurement, not a batch; its length against indices is the reference's check.
    return as_array(z, "z", (None,), finite=False), as_array(R, "R", (None, None), finite=False)


def _update_result(res: ekf.UpdateResult) -> dict:
    return {
        "x": res.x,
        "P": res.P,
        "innovation": res.innovation,
        "S": res.S,
        "nis": float(res.nis),
        "accepted": bool(res.accepted),
    }


def ekf_transition(x: Any, dt: Any) -> dict:
    return {"x": ekf.transition(_state(x), dt)}


def ekf_transition_jacobian(x: Any, dt: Any) -> dict:
    return {"F": ekf.transition_jacobian(_state(x), dt)}


def ekf_predict(x: Any, P: Any, dt: Any, Q: Any, q_convention: Any) -> dict:
    xp, Pp = ekf.predict(_state(x), _cov(P, "P"), dt, _cov(Q, "Q"), q_convention=q_convention)
    return {"x": xp, "P": Pp}


def ekf_update(x: Any, P: Any, z: Any, R: Any, indices: Any, gate: Any) -> dict:
    zz, RR = _measurement(z, R)
    return _update_result(ekf.update(_state(x), _cov(P, "P"), zz, RR, indices, gate=gate))


def ekf_step(
    x: Any, P: Any, dt: Any, Q: Any, q_convention: Any, z: Any, R: Any, indices: Any, gate: Any
) -> dict:
    zz, RR = _measurement(z, R)
    xp, Pp = ekf.predict(_state(x), _cov(P, "P"), dt, _cov(Q, "Q"), q_convention=q_convention)
    return _update_result(ekf.update(xp, Pp, zz, RR, indices, gate=gate))


class BatchFilterEKF(Adapter):
    """The ``ekf`` operations on a :class:`agvloc.reference.ekf.BatchFilter` of one filter, with
    the engine :attr:`backend`: ``ekf_predict``, ``ekf_update`` and ``ekf_step`` run on it
    (validated, as a user's call would be); ``ekf_transition`` and
    ``ekf_transition_jacobian`` are the reference's (no engine exposes them alone)."""

    backend = "numpy"
    version = reference.__version__
    capabilities = frozenset({CAPABILITY})

    def __init__(self) -> None:
        self.name = f"agvloc-batchfilter-{self.backend}"
        # built or imported now: a backend this machine lacks fails here (ImportError)
        ekf.BatchFilter(np.zeros((1, ekf.STATE_SIZE)), np.eye(ekf.STATE_SIZE), backend=self.backend)  # type: ignore[arg-type]

    def call(self, op: str, args: dict[str, Any]) -> Any:
        try:
            return super().call(op, args)
        except LocalizationError as exc:
            raise Rejected(exc.kind, exc.argument, str(exc)) from exc

    def _bank(self, x: Any, P: Any) -> ekf.BatchFilter:
        return ekf.BatchFilter(_state(x)[None], _cov(P, "P")[None], backend=self.backend)  # type: ignore[arg-type]

    @staticmethod
    def _result(bank: ekf.BatchFilter, res: ekf.BatchUpdate) -> dict:
        return {
            "x": bank.x[0],
            "P": bank.P[0],
            "innovation": res.innovation[0],
            "S": res.S[0],
            "nis": float(res.nis[0]),
            "accepted": bool(res.accepted[0]),
        }

    def ekf_transition(self, x: Any, dt: Any) -> dict:
        return ekf_transition(x, dt)

    def ekf_transition_jacobian(self, x: Any, dt: Any) -> dict:
        return ekf_transition_jacobian(x, dt)

    def ekf_predict(self, x: Any, P: Any, dt: Any, Q: Any, q_convention: Any) -> dict:
        bank = self._bank(x, P)
        bank.predict(dt, _cov(Q, "Q"), q_convention=q_convention)
        return {"x": bank.x[0], "P": bank.P[0]}

    def ekf_update(self, x: Any, P: Any, z: Any, R: Any, indices: Any, gate: Any) -> dict:
        zz, RR = _measurement(z, R)
        bank = self._bank(x, P)
        return self._result(bank, bank.update(zz, RR, indices, gate=gate))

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
        zz, RR = _measurement(z, R)
        bank = self._bank(x, P)
        res = bank.step(dt, _cov(Q, "Q"), zz, RR, indices, q_convention=q_convention, gate=gate)
        return self._result(bank, res)


class NumbaBatchFilter(BatchFilterEKF):
    """:class:`BatchFilterEKF` on ``backend="numba"`` (one compiled kernel per filter)."""

    backend = "numba"


class NumbaSoaBatchFilter(BatchFilterEKF):
    """:class:`BatchFilterEKF` on ``backend="numba-soa"`` (struct of arrays, numba)."""

    backend = "numba-soa"


class NativeBatchFilter(BatchFilterEKF):
    """:class:`BatchFilterEKF` on ``backend="native"`` (struct of arrays, C++)."""

    backend = "native"
