"""scipy: ``frames`` (``Rotation``, ``RigidTransform``) and ``trilateration`` (ML fix).

frames
    ``Rotation.from_quat`` / ``as_quat`` (scipy's order is the protocol's x, y, z, w),
    ``Rotation.from_euler("xyz", rpy)`` / ``as_euler("xyz")`` (lower case: extrinsic
    x, then y, then z, which is ROS's roll-pitch-yaw ``R = Rz(yaw) Ry(pitch) Rx(roll)``),
    and ``RigidTransform`` for compose (``T_b_c * T_a_b``), ``inv`` and ``apply``.
    One variant: no parameter of these calls changes the answer.

trilateration
    ``trilaterate_ml``: ``scipy.optimize.least_squares`` on the residuals of the
    noise model (``ln r_i - ln |x - B_i|`` or ``r_i - |x - B_i|``), from a linear fix
    the adapter solves with ``scipy.linalg.lstsq`` (differences with the mean beacon).
    Defaults: ``least_squares``'s tolerances (1e-8); tuned: ``xtol = ftol = gtol =
    1e-14``. The other operations (the linear system of eqs 5.9-5.15, its thesis
    solvers, the batch, the CRLB, eq 5.21) have no scipy call: delegated.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.spatial.transform import RigidTransform, Rotation

from agvloc.conformance.adapters._base import LibraryAdapter
from agvloc.conformance.adapters._frames import Array, FramesAdapter, Pose, f64

__all__ = ["ScipyFrames", "ScipyTrilaterationDefaults", "ScipyTrilaterationTuned"]


def _rigid(R: Array, t: Array) -> RigidTransform:
    return RigidTransform.from_components(t, Rotation.from_matrix(R))


def _parts(T: RigidTransform) -> Pose:
    return T.rotation.as_matrix(), T.translation


class ScipyFrames(FramesAdapter):
    """``frames`` through scipy.spatial.transform.Rotation and RigidTransform."""

    name = "scipy-frames"
    library = "scipy"

    def _q2m(self, q: Array) -> Array:
        return Rotation.from_quat(q).as_matrix()

    def _m2q(self, R: Array) -> Array:
        return Rotation.from_matrix(R).as_quat()

    def _rpy2m(self, rpy: Array) -> Array:
        return Rotation.from_euler("xyz", rpy).as_matrix()

    def _m2rpy(self, R: Array) -> Array:
        return Rotation.from_matrix(R).as_euler("xyz")

    def _compose(self, R_b_c: Array, t_b_c: Array, R_a_b: Array, t_a_b: Array) -> Pose:
        return _parts(_rigid(R_b_c, t_b_c) * _rigid(R_a_b, t_a_b))

    def _invert(self, R_a_b: Array, t_a_b: Array) -> Pose:
        return _parts(_rigid(R_a_b, t_a_b).inv())

    def _apply(self, R_a_b: Array, t_a_b: Array, points_a: Array) -> Array:
        return _rigid(R_a_b, t_a_b).apply(points_a)


class ScipyTrilaterationDefaults(LibraryAdapter):
    """``trilaterate_ml`` through scipy.optimize.least_squares with its default tolerances."""

    name = "scipy-trilateration"
    library = "scipy"
    capabilities = frozenset({"trilateration"})
    delegated = frozenset(
        {"linearize", "trilaterate_lls", "trilaterate_lls_batch", "crlb", "receiver_to_vehicle"}
    )
    tolerances: ClassVar[dict[str, float]] = {}

    def trilaterate_ml(
        self, beacons: Any, ranges: Any, usable: Any, known_height: Any, noise: Any
    ) -> dict:
        b, r = f64(beacons).reshape(-1, 3), f64(ranges).reshape(-1)
        if usable is not None:
            keep = np.asarray(usable, dtype=bool)
            b, r = b[keep], r[keep]
        dims = 3 if known_height is None else 2
        # linear start: |x - B_i|^2 - |x - c|^2 is linear in x (c the mean beacon)
        c = b.mean(axis=0)
        A = 2.0 * (b - c)[:, :dims]
        sq = np.sum(b**2, axis=1)
        rhs = sq - sq.mean() - (r**2 - np.mean(r**2))
        if dims == 2:
            rhs -= 2.0 * (b[:, 2] - c[2]) * float(known_height)
        x0 = scipy.linalg.lstsq(A, rhs)[0]

        def full(x: Array) -> Array:
            return x if dims == 3 else np.array([x[0], x[1], float(known_height)])

        def residuals(x: Array) -> Array:
            d = np.linalg.norm(full(x) - b, axis=1)
            return np.log(r) - np.log(d) if noise == "log_normal" else r - d

        fit = scipy.optimize.least_squares(residuals, x0, **self.tolerances)
        return {"position": full(fit.x)}


class ScipyTrilaterationTuned(ScipyTrilaterationDefaults):
    """As the defaults, with least_squares's tolerances at 1e-14."""

    name = "scipy-trilateration-tuned"
    variant = "tuned"
    tolerances: ClassVar[dict[str, float]] = {"xtol": 1e-14, "ftol": 1e-14, "gtol": 1e-14}
