"""Reference adapter for the ``ekf`` capability (thesis ch. 6, robot_localization's model).

The protocol's EKF operations take one filter: a state (15,), covariances (15, 15), a
measurement (m,) with its covariance (m, m) and the measured state indices. Batches of
filters are a feature of the Python API (:mod:`reference.ekf`), not of the contract.
"""

from __future__ import annotations

from typing import Any

from reference import ekf
from reference.validation import as_array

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
