"""Broken ``trilateration`` implementations (thesis 5.2, eqs 5.9-5.21, CRLB)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.conformance.implementation import Rejected
from agvloc.reference import trilateration as tri
from agvloc.reference.errors import DegenerateGeometryError


def _a(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


class _Tri(BrokenReference):
    claims = ("trilateration",)


class NMinus2Equations(_Tri):
    """The text's count after eq 5.12: n - 2 equations (the last beacon's row is lost)."""

    def linearize(self, beacons: Any, ranges: Any, reference: Any, known_height: Any) -> dict:
        good = self.reference(
            "linearize",
            beacons=beacons,
            ranges=ranges,
            reference=reference,
            known_height=known_height,
        )
        return {"A": _a(good["A"])[:-1], "b": _a(good["b"])[:-1], "origin": good["origin"]}

    def trilaterate_lls(
        self, beacons: Any, ranges: Any, usable: Any, reference: Any, known_height: Any, solver: Any
    ) -> dict:
        good = self.reference(
            "trilaterate_lls",
            beacons=beacons,
            ranges=ranges,
            usable=usable,
            reference=reference,
            known_height=known_height,
            solver=solver,
        )
        b, r = _a(beacons), _a(ranges)
        used = list(good["used"])
        ref = good["reference"] if good["reference"] is not None else "mean"
        local: Any = ref if ref == "mean" else used.index(ref)
        system = tri.linearize(b[used], r[used], local, known_height=known_height)
        A, rhs = system.A[:-1], system.b[:-1]  # n - 2 rows
        rank, cond = tri.rank_and_condition(A)
        if rank < A.shape[1]:
            raise DegenerateGeometryError("beacons", f"rank {rank} with n - 2 equations")
        position = system.origin.copy()
        position[: A.shape[1]] += np.linalg.lstsq(A, rhs, rcond=None)[0]
        if known_height is not None:
            position[2] = float(known_height)
        return {**good, "position": position, "rank": rank, "condition_number": cond}


class CoplanarPseudoInverseAs3DFix(_Tri):
    """Listing B.2: pinv(A^T A) A^T b on coplanar beacons, z = z_0 presented as a 3D fix."""

    def trilaterate_lls(
        self, beacons: Any, ranges: Any, usable: Any, reference: Any, known_height: Any, solver: Any
    ) -> dict:
        try:
            return self.reference(
                "trilaterate_lls",
                beacons=beacons,
                ranges=ranges,
                usable=usable,
                reference=reference,
                known_height=known_height,
                solver=solver,
            )
        except Rejected as exc:
            if exc.kind != "degenerate_geometry" or known_height is not None:
                raise
        b, r = _a(beacons), _a(ranges)
        idx = list(range(len(b))) if usable is None else [i for i, u in enumerate(usable) if u]
        if len(idx) < 4:
            raise DegenerateGeometryError("beacons", "fewer than 4 beacons")
        system = tri.linearize(b[idx], r[idx], 0)
        rho = np.linalg.pinv(system.A.T @ system.A) @ system.A.T @ system.b
        return {
            "position": system.origin + rho,
            "used": idx,
            "reference": idx[0],
            "rank": 3,
            "condition_number": 1.0,
            "dims": 3,
        }


class Eq521WithoutRotation(_Tri):
    """Eq 5.21 as printed: V = P - T_r^v, ignoring the vehicle's rotation."""

    def receiver_to_vehicle(self, p_receiver: Any, R_v_w: Any, t_r_v: Any) -> dict:
        self.reference("receiver_to_vehicle", p_receiver=p_receiver, R_v_w=R_v_w, t_r_v=t_r_v)
        return {"p_vehicle": _a(p_receiver) - _a(t_r_v)}


class LinearFixAsMaximumLikelihood(_Tri):
    """The linear (LLS) fix returned as the maximum-likelihood one."""

    def trilaterate_ml(
        self, beacons: Any, ranges: Any, usable: Any, known_height: Any, noise: Any
    ) -> dict:
        self.reference(
            "trilaterate_ml",
            beacons=beacons,
            ranges=ranges,
            usable=usable,
            known_height=known_height,
            noise=noise,
        )
        res = self.reference(
            "trilaterate_lls",
            beacons=beacons,
            ranges=ranges,
            usable=usable,
            reference="mean",
            known_height=known_height,
            solver="normal",
        )
        return {"position": res["position"]}


class CrlbWithoutSquare(_Tri):
    """The Fisher factor b = 10 a / (sigma ln 10), not squared."""

    def crlb(
        self, beacons: Any, position: Any, exponent: Any, sigma_db: Any, known_height: Any
    ) -> dict:
        good = self.reference(
            "crlb",
            beacons=beacons,
            position=position,
            exponent=exponent,
            sigma_db=sigma_db,
            known_height=known_height,
        )
        factor = 10.0 * float(exponent) / (float(sigma_db) * math.log(10.0))
        return {"covariance": _a(good["covariance"]) * factor}


class FailedEpochsDropped(_Tri):
    """A batch that silently drops the epochs it cannot solve."""

    def trilaterate_lls_batch(
        self, beacons: Any, ranges: Any, usable: Any, reference: Any, known_height: Any
    ) -> dict:
        good = self.reference(
            "trilaterate_lls_batch",
            beacons=beacons,
            ranges=ranges,
            usable=usable,
            reference=reference,
            known_height=known_height,
        )
        keep = [i for i, s in enumerate(good["status"]) if int(s) == 0]
        return {
            "status": [0] * len(keep),
            "rank": [int(good["rank"][i]) for i in keep],
            "positions": good["positions"],
        }


BROKEN = [
    Broken(
        "agvloc.conformance.broken.trilateration:NMinus2Equations",
        "trilateration",
        ("5.9-5.15", "5.9-5.20"),
        "n - 2 equations after linearizing",
    ),
    Broken(
        "agvloc.conformance.broken.trilateration:CoplanarPseudoInverseAs3DFix",
        "trilateration",
        ("5.19",),
        "coplanar pseudo-inverse answer presented as a 3D fix",
    ),
    Broken(
        "agvloc.conformance.broken.trilateration:Eq521WithoutRotation",
        "trilateration",
        ("5.21",),
        "eq 5.21 without the vehicle's rotation",
    ),
    Broken(
        "agvloc.conformance.broken.trilateration:LinearFixAsMaximumLikelihood",
        "trilateration",
        ("5.2 ML",),
        "the LLS fix passed off as the ML fix",
    ),
    Broken(
        "agvloc.conformance.broken.trilateration:CrlbWithoutSquare",
        "trilateration",
        ("CRLB",),
        "Fisher factor not squared",
    ),
    Broken(
        "agvloc.conformance.broken.trilateration:FailedEpochsDropped",
        "trilateration",
        ("5.9-5.20",),
        "failed epochs dropped silently from a batch",
    ),
]
