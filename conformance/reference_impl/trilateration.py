"""Reference adapter for the ``trilateration`` capability (thesis 5.2, eqs 5.9-5.21).

Options that change the answer (reference beacon, solver, known height, noise
model) are required protocol arguments; ``usable`` and ``known_height`` may be
null (all beacons; a 3D solve). Batch statuses are the integer codes of
:class:`agvloc.reference.trilateration.Status`, and batch positions are those of the
epochs whose status is OK (0), in epoch order, so that no NaN goes on the wire.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.reference import trilateration as tri
from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import as_array

CAPABILITY = "trilateration"


def _beacons(value: Any) -> np.ndarray:
    return as_array(value, "beacons", (None, 3), finite=False)


def _mask(value: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    if value is None:
        return None
    if not isinstance(value, list):
        raise InvalidArgumentError("usable", "must be a list of booleans or null")
    m = np.asarray(value, dtype=object)
    if m.shape != shape:
        raise ShapeError("usable", f"expected shape {shape} to match ranges, got {m.shape}")
    if not all(isinstance(x, bool) for x in m.flat):
        raise InvalidArgumentError("usable", "entries must be booleans")
    return m.astype(bool)


def _reference(value: Any) -> Any:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise InvalidArgumentError("reference", f"must be an index or a name, got {value!r}")
    return value


def linearize(beacons: Any, ranges: Any, reference: Any, known_height: Any) -> dict:
    ref = _reference(reference)
    system = tri.linearize(_beacons(beacons), ranges, ref, known_height=known_height)
    return {"A": system.A, "b": system.b, "origin": system.origin}


def trilaterate_lls(
    beacons: Any, ranges: Any, usable: Any, reference: Any, known_height: Any, solver: Any
) -> dict:
    b = _beacons(beacons)
    mask = _mask(usable, (b.shape[0],))
    res = tri.trilaterate_lls(
        b,
        ranges,
        usable=mask,
        reference=_reference(reference),
        known_height=known_height,
        solver=solver,
    )
    return {
        "position": res.position,
        "used": list(res.used),
        "reference": res.reference,
        "rank": res.rank,
        "condition_number": res.condition_number,
        "dims": res.dims,
    }


def trilaterate_lls_batch(
    beacons: Any, ranges: Any, usable: Any, reference: Any, known_height: Any
) -> dict:
    b = _beacons(beacons)
    r = as_array(ranges, "ranges", (None, b.shape[0]))
    mask = _mask(usable, r.shape)
    res = tri.trilaterate_lls_batch(
        b, r, mask, reference=_reference(reference), known_height=known_height
    )
    return {
        "status": res.status.astype(int),
        "rank": res.rank,
        "positions": res.positions[res.ok],
    }


def trilaterate_ml(beacons: Any, ranges: Any, usable: Any, known_height: Any, noise: Any) -> dict:
    b = _beacons(beacons)
    mask = _mask(usable, (b.shape[0],))
    res = tri.trilaterate_ml(b, ranges, usable=mask, known_height=known_height, noise=noise)
    return {"position": res.position}


def receiver_to_vehicle(p_receiver: Any, R_v_w: Any, t_r_v: Any) -> dict:
    p = as_array(p_receiver, "p_receiver", (3,), finite=False)
    R = as_array(R_v_w, "R_v_w", (3, 3), finite=False)
    t = as_array(t_r_v, "t_r_v", (3,), finite=False)
    return {"p_vehicle": tri.receiver_to_vehicle(p, R, t)}


def crlb(beacons: Any, position: Any, exponent: Any, sigma_db: Any, known_height: Any) -> dict:
    if not isinstance(known_height, bool):
        raise InvalidArgumentError("known_height", "must be a boolean")
    return {
        "covariance": tri.crlb(
            _beacons(beacons), position, exponent, sigma_db, known_height=known_height
        )
    }
