"""Tightly coupled Wi-Fi RSSI in the EKF: each link's RSSI fused directly (issue 14).

**Not in the thesis.** The thesis (Giacomazzo 2020, ch. 5-6, Listing B.2) turns RSSI into
ranges (eq 5.5), trilaterates a position (eqs 5.9-5.20) and fuses that position into the
15-state EKF (ch. 6) as a selection measurement (:data:`agvloc.reference.ekf.MEASUREMENT_INDICES`,
``"wifi_position"``). This module fuses the readings themselves: eq 5.4 is the measurement
function ``h(x)`` of the vehicle state, with its exact analytic Jacobian, so a single link,
or two, still informs the filter, and no trilateration is needed.

Measurement model (link i, transmitter ``B_i``)::

    p_r   = p + R_v^w(roll, pitch, yaw) t_r_v            (eq 5.21, corrected: errata T3)
    d_i   = |p_r - B_i|
    h_i   = P0 - 10 a log10(d_i) - b                      (eq 5.4; x of eq 5.4 is b + e_i)
    P0    = Pt + Gt + Gr + 20 log10(lambda) - 20 log10(4 pi)

Shadowing, two forms (the caller chooses; there is no default):

``"per_link"``
    Independent shadowing per link (the model the Cramer-Rao bound of
    :func:`agvloc.reference.trilateration.crlb` assumes): no bias, ``b = 0``, ``R = sigma^2 I``,
    state of 15 entries (eq 6.10) stepped by :func:`agvloc.reference.ekf.predict`.
``"common_mode"``
    Listing B.2's shadowing is one draw per epoch shared by every link (errata R4). It is
    modelled as a 16th state ``b`` [dB], shared by all links, a first-order Gauss-Markov
    process of correlation time ``tau`` and stationary standard deviation ``sigma``
    (:class:`BiasModel`; ``tau -> 0`` is Listing B.2's fresh draw per epoch, ``tau = inf``
    a random walk or a random constant), plus a per-link residual ``e_i ~ N(0, sigma_l^2)``.
    With three or more links the shared draw is observable, so it no longer shifts the fix.
    **The 16-state augmented filter is an extension, not in the thesis.**

Variable-size measurement: only the links above the cut-off (thesis 5.2.1,
:func:`agvloc.reference.rssi.usable_transmitters`) are fused, in increasing transmitter order;
a NaN reading is a link not heard. Row j of ``h``, ``H``, the innovation and ``S`` always
belongs to transmitter ``links[j]``: a link dropping out removes its row and never moves
another transmitter's reading onto the wrong geometry.

Censoring: only readings above the cut-off are fused, so a link near the cut-off is biased
upwards (the low draws are missing). Keep the cut-off several sigma below the links used,
or accept the bias.

Conventions
-----------
State as :mod:`agvloc.reference.ekf` (eq 6.10): ``x, y, z`` world position [m] (ENU, REP-103),
``roll, pitch, yaw`` [rad] with ``R_v^w = Rz(yaw) Ry(pitch) Rx(roll)``, body-frame rates;
index 15 is ``b`` [dB] in the augmented filter (a positive ``b`` weakens every link, as a
positive ``x`` does in eq 5.4). ``t_r_v`` is the receiver's position in the vehicle frame
(body x forward, y left, z up) [m]. Transmitters are an ``(N, 3)`` array of world
positions [m]. RSSI and ``P0`` in dBm, shadowing in dB, exponent ``a`` dimensionless.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from agvloc.reference import ekf, rssi
from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    NonFiniteError,
    ShapeError,
)
from agvloc.reference.frames import rpy_to_matrix
from agvloc.reference.validation import (
    MAX_SIZE,
    as_array,
    as_bool,
    as_int,
    as_positive,
    as_scalar,
    finite_result,
)

__all__ = [
    "AUGMENTED_STATE_SIZE",
    "BIAS_INDEX",
    "BiasModel",
    "RssiFix",
    "ShadowingForm",
    "WifiUpdate",
    "augment",
    "constant_velocity_model",
    "posterior_crb",
    "predict_augmented",
    "receiver_position",
    "rssi_fisher_information",
    "rssi_measurement",
    "rssi_measurement_jacobian",
    "rssi_position_fix",
    "usable_links",
    "wifi_update",
]

FloatArray = NDArray[np.float64]
ShadowingForm = Literal["per_link", "common_mode"]

#: Size of the augmented state: the 15 of eq 6.10 and the common-mode shadowing ``b``.
AUGMENTED_STATE_SIZE = 16
#: Index of ``b`` [dB] in the augmented state.
BIAS_INDEX = 15

_LN10 = math.log(10.0)
_SHADOWING_SIZES: dict[str, int] = {"per_link": ekf.STATE_SIZE, "common_mode": 16}
# Positions of one metre and less from a transmitter are the near field of eq 5.2 (d0 = 1 m);
# closer than this the log is not even defined in floating point.
_MIN_DISTANCE = 1e-9


# ------------------------------------------------------------------------------- checks


def _shadowing(value: object) -> ShadowingForm:
    if value not in _SHADOWING_SIZES:
        raise InvalidArgumentError(
            "shadowing", f"must be 'per_link' or 'common_mode', got {value!r}"
        )
    return value  # type: ignore[return-value]


def _state(x: ArrayLike, name: str = "x") -> FloatArray:
    arr = as_array(x, name, (None,))
    if arr.shape[0] not in (ekf.STATE_SIZE, AUGMENTED_STATE_SIZE):
        raise ShapeError(name, f"expected 15 (eq 6.10) or 16 (with b) entries, got {arr.shape}")
    return arr


def _covariance(P: ArrayLike, name: str, n: int) -> FloatArray:
    """``P`` as a symmetric positive semi-definite (n, n) matrix, or a typed error."""
    arr = as_array(P, name, (n, n))
    scale = max(float(np.max(np.abs(arr))), 1e-300)
    if float(np.max(np.abs(arr - arr.T))) > 1e-9 * scale:
        raise InvalidArgumentError(name, "not symmetric")
    eig = np.linalg.eigvalsh(0.5 * (arr + arr.T))
    if eig[0] < -1e-9 * max(float(np.max(np.abs(eig))), 1e-300):
        raise InvalidArgumentError(
            name, f"not positive semi-definite (smallest eigenvalue {eig[0]:.3g})"
        )
    return arr


def _transmitters(value: ArrayLike) -> FloatArray:
    return as_array(value, "transmitters", (None, 3))


def _radio(value: object) -> rssi.RadioSpec:
    if not isinstance(value, rssi.RadioSpec):
        raise InvalidArgumentError(
            "radio", f"expected a agvloc.reference.rssi.RadioSpec, got {type(value).__name__}"
        )
    return value


def _bias_model(value: object) -> BiasModel:
    if not isinstance(value, BiasModel):
        raise InvalidArgumentError("bias", f"expected a BiasModel, got {type(value).__name__}")
    return value


def _links(links: ArrayLike | None, n_tx: int) -> tuple[int, ...]:
    if links is None:
        return tuple(range(n_tx))
    if isinstance(links, tuple) and all(type(i) is int for i in links):
        out = links  # the validated indices of usable_links, passed on internally
    else:
        # real, finite numbers in a 1-D array (bools, NaN, strings refused, named links)
        arr = as_array(links, "links", (None,))
        if not np.all(arr == np.round(arr)):
            raise InvalidArgumentError("links", "not integer transmitter indices")
        out = tuple(int(i) for i in arr)
    if any(not 0 <= i < n_tx for i in out):
        raise InvalidArgumentError("links", f"{list(out)} outside the transmitters 0..{n_tx - 1}")
    if len(set(out)) != len(out):
        raise InvalidArgumentError("links", f"repeated transmitters in {list(out)}")
    return out


# --------------------------------------------------------------------- the model (5.4)


def receiver_position(x: ArrayLike, t_r_v: ArrayLike) -> FloatArray:
    """World position of the receiver, ``p + R_v^w t_r_v`` (eq 5.21 inverted, corrected).

    Eq 5.21 prints ``V = P - T_r^v``, which ignores the vehicle's rotation (errata T3); the
    offset is fixed in the body frame, so it turns with the vehicle: ``R_v^w =
    Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`agvloc.reference.frames.rpy_to_matrix`; with roll =
    pitch = 0 a rotation by the yaw). ``x`` is the 15- or 16-entry state, ``t_r_v`` (3,) in
    the vehicle frame [m]; result (3,) world ENU [m].
    """
    s = _state(x)
    t = as_array(t_r_v, "t_r_v", (3,))
    R = rpy_to_matrix(s[ekf.ORIENTATION])
    return np.asarray(s[ekf.POSITION] + R @ t, dtype=np.float64)


def _geometry(
    x: FloatArray, beacons: FloatArray, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Receiver-minus-beacon vectors (m, 3), distances (m,), and ``R`` (3, 3)."""
    R = rpy_to_matrix(x[ekf.ORIENTATION])
    diff = x[ekf.POSITION] + R @ t - beacons
    finite_result(diff, "x", "the receiver's offset from a transmitter")
    with np.errstate(over="ignore"):  # an overflow is handled below
        d = np.sqrt(np.sum(diff * diff, axis=1))
    big = ~np.isfinite(d)
    if big.any():  # |diff|^2 beyond float64 (its rows are far from 0): the norm, scaled
        scale = np.max(np.abs(diff[big]), axis=1)
        d[big] = scale * np.sqrt(np.sum((diff[big] / scale[:, None]) ** 2, axis=1))
    if np.any(d < _MIN_DISTANCE):
        raise DegenerateGeometryError("x", "the receiver is on a transmitter (log10(0) in eq 5.4)")
    return diff, d, R


def _inputs(
    x: ArrayLike,
    transmitters: ArrayLike,
    t_r_v: ArrayLike,
    exponent: float,
    links: ArrayLike | None,
) -> tuple[FloatArray, FloatArray, FloatArray, float, tuple[int, ...]]:
    s = _state(x)
    tx = _transmitters(transmitters)
    t = as_array(t_r_v, "t_r_v", (3,))
    a = as_positive(exponent, "exponent")
    return s, tx, t, a, _links(links, tx.shape[0])


def rssi_measurement(
    x: ArrayLike,
    transmitters: ArrayLike,
    radio: rssi.RadioSpec,
    exponent: float,
    t_r_v: ArrayLike,
    links: ArrayLike | None = None,
) -> FloatArray:
    """The measurement function ``h(x)``: eq 5.4 per link at the state's receiver [dBm].

    ``h_i = P0 - 10 a log10(|p + R_v^w t_r_v - B_i|) - b`` for the transmitters ``links``
    (all, in order, when None), row j for transmitter ``links[j]``. ``b = x[15]`` in the
    augmented 16-entry state (not in the thesis: Listing B.2's shared draw as a state), 0
    for the 15-entry state. ``P0`` is :attr:`agvloc.reference.rssi.RadioSpec.reference_power_dbm`;
    the same value as :func:`agvloc.reference.rssi.received_power_dbm` with ``shadowing_db = b``.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        Bad argument, named.
    DegenerateGeometryError
        The receiver is on a transmitter (``x`` named).
    """
    s, tx, t, a, idx = _inputs(x, transmitters, t_r_v, exponent, links)
    return _h(s, tx, _radio(radio), a, t, idx)


def _h(
    s: FloatArray,
    tx: FloatArray,
    radio: rssi.RadioSpec,
    a: float,
    t: FloatArray,
    idx: tuple[int, ...],
) -> FloatArray:
    """:func:`rssi_measurement` on validated arguments."""
    _, d, _ = _geometry(s, tx[list(idx)], t)
    b = float(s[BIAS_INDEX]) if s.shape[0] == AUGMENTED_STATE_SIZE else 0.0
    h = np.asarray(radio.reference_power_dbm - 10.0 * a * np.log10(d) - b, dtype=np.float64)
    finite_result(h, "exponent", "the RSSI of eq 5.4")
    return h


def _rotation_derivatives(rpy: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``dR/droll, dR/dpitch, dR/dyaw`` of ``R = Rz(y) Ry(p) Rx(r)``.

    ``d/dtheta R_axis(theta) = R_axis(theta) [e_axis]_x``, so each factor's derivative
    is the factor times the generator of its axis.
    """
    r, p, y = (float(v) for v in rpy)

    def rx(a: float) -> FloatArray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    def ry(a: float) -> FloatArray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def rz(a: float) -> FloatArray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    gx = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    gy = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    gz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    Rx, Ry, Rz = rx(r), ry(p), rz(y)
    return Rz @ Ry @ Rx @ gx, Rz @ Ry @ gy @ Rx, Rz @ gz @ Ry @ Rx


def rssi_measurement_jacobian(
    x: ArrayLike,
    transmitters: ArrayLike,
    radio: rssi.RadioSpec,
    exponent: float,
    t_r_v: ArrayLike,
    links: ArrayLike | None = None,
) -> FloatArray:
    """``H = dh/dx`` of :func:`rssi_measurement` (eqs 6.3 and 5.4), shape (m, n), exact.

    With ``g_i = (p_r - B_i) / d_i^2`` and ``k = 10 a / ln 10``::

        dh_i/dp     = -k g_i^T                        (columns 0-2)
        dh_i/dtheta = -k g_i^T (dR/dtheta) t_r_v      (columns 3-5: roll, pitch, yaw)
        dh_i/db     = -1                              (column 15, augmented state only)

    every other column zero (the rates do not enter eq 5.4). ``n`` is the state's size (15
    or 16). The radio constants do not enter ``H``; ``radio`` is taken for symmetry with
    :func:`rssi_measurement`.
    """
    s, tx, t, a, idx = _inputs(x, transmitters, t_r_v, exponent, links)
    _radio(radio)
    return _jacobian(s, tx, a, t, idx)


def _jacobian(
    s: FloatArray, tx: FloatArray, a: float, t: FloatArray, idx: tuple[int, ...]
) -> FloatArray:
    """:func:`rssi_measurement_jacobian` on validated arguments."""
    diff, d, _ = _geometry(s, tx[list(idx)], t)
    k = 10.0 * a / _LN10
    with np.errstate(over="ignore"):  # an overflow takes the scaled path
        dd = d * d
    g = diff / dd[:, None] if np.isfinite(dd).all() else (diff / d[:, None]) / d[:, None]
    H = np.zeros((len(idx), s.shape[0]))
    H[:, ekf.POSITION] = -k * g
    for j, dR in enumerate(_rotation_derivatives(s[ekf.ORIENTATION])):
        H[:, 3 + j] = -k * (g @ (dR @ t))
    if s.shape[0] == AUGMENTED_STATE_SIZE:
        H[:, BIAS_INDEX] = -1.0
    finite_result(H, "exponent", "the Jacobian of eq 5.4")
    return H


def usable_links(rssi_dbm: ArrayLike, cutoff_dbm: float) -> tuple[int, ...]:
    """Indices of the transmitters whose reading is above the cut-off (thesis 5.2.1).

    ``rssi_dbm`` (N,) in dBm, NaN for a link not heard at all (infinity is an error). A
    reading is usable when it is strictly above ``cutoff_dbm``
    (:func:`agvloc.reference.rssi.usable_transmitters`, Listing B.2's ``r > -75``). Increasing
    order: the j-th usable link is transmitter ``links[j]``, whatever dropped out before it.
    """
    r = as_array(rssi_dbm, "rssi_dbm", (None,), finite=False)
    if np.any(np.isinf(r)):
        raise InvalidArgumentError("rssi_dbm", "contains infinity (NaN means not heard)")
    heard = np.isfinite(r)
    above = np.zeros(r.shape, dtype=bool)
    above[heard] = rssi.usable_transmitters(r[heard], cutoff_dbm)
    as_scalar(cutoff_dbm, "cutoff_dbm")  # checked even when nothing was heard
    return tuple(int(i) for i in np.flatnonzero(above))


# ----------------------------------------------------------------- the update (6.7-6.9)


class WifiUpdate(NamedTuple):
    """What :func:`wifi_update` returns.

    Attributes
    ----------
    x, P:
        A-posteriori state (n,) and covariance (n, n); the prior where not accepted.
    links:
        Transmitter index of each row (increasing), the links above the cut-off.
    innovation:
        ``z - h(x(k|k-1))`` per link [dB], (m,).
    S:
        ``H P H^T + R`` (m, m).
    nis:
        ``nu^T S^-1 nu`` (chi-square with m degrees of freedom when consistent); 0 with no link.
    accepted:
        False when the gate rejected the update or no link was above the cut-off.
    """

    x: FloatArray
    P: FloatArray
    links: tuple[int, ...]
    innovation: FloatArray
    S: FloatArray
    nis: float
    accepted: bool


def wifi_update(
    x: ArrayLike,
    P: ArrayLike,
    rssi_dbm: ArrayLike,
    transmitters: ArrayLike,
    radio: rssi.RadioSpec,
    exponent: float,
    t_r_v: ArrayLike,
    *,
    cutoff_dbm: float,
    link_sigma_db: float,
    shadowing: ShadowingForm,
    gate: float | None = None,
) -> WifiUpdate:
    """EKF correction with every usable link's RSSI (eqs 6.7-6.9 with ``h`` of eq 5.4).

    Not in the thesis (it fuses trilaterated positions). :func:`agvloc.reference.ekf.update` needs
    ``h`` to be a selection of state entries (a constant 0/1 ``H``); here ``H`` is dense
    and changes with the state, so the same equations are written for it. With ``x, P`` the a-priori
    ``x(k|k-1), P(k|k-1)``, ``h, H`` at ``x(k|k-1)`` (errata E2) for the links above the
    cut-off (:func:`usable_links`; a NaN in ``rssi_dbm`` is a link not heard), ``R =
    link_sigma_db^2 I``::

        nu = z - h(x),  S = H P H^T + R,  L = P H^T S^-1 (n x m, errata E3)
        x <- x + L nu (angles wrapped),   P <- (I - L H) P (I - L H)^T + L R L^T  (6.8)

    ``shadowing="per_link"``: ``x`` has 15 entries and ``link_sigma_db`` is the whole
    shadowing std (6 dB in Listing B.2). ``"common_mode"``: ``x`` has 16 (the last is
    ``b``, :func:`augment`), and ``link_sigma_db`` is the per-link residual only (> 0: a
    purely common error would make ``S`` singular).

    ``gate`` (Mahalanobis distance): an update with ``nis >= gate^2`` is rejected and
    leaves ``x, P`` unchanged; it guards against an outlier reading or a wrong
    transmitter position (``scipy.stats.chi2.ppf(0.999, m) ** 0.5`` is a usual choice).

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        Bad argument, named (``x`` when its size does not match ``shadowing``).
    DegenerateGeometryError
        ``S`` not positive definite (``link_sigma_db`` named), or the receiver on a
        transmitter (``x``).
    """
    form = _shadowing(shadowing)
    radio = _radio(radio)
    s = _state(x)
    n = _SHADOWING_SIZES[form]
    if s.shape[0] != n:
        raise ShapeError("x", f"shadowing={form!r} needs {n} state entries, got {s.shape[0]}")
    cov = _covariance(P, "P", n)
    tx = _transmitters(transmitters)
    r = as_array(rssi_dbm, "rssi_dbm", (tx.shape[0],), finite=False)
    t = as_array(t_r_v, "t_r_v", (3,))
    a = as_positive(exponent, "exponent")
    sigma = as_positive(link_sigma_db, "link_sigma_db")
    if gate is not None:
        gate = as_positive(gate, "gate")
    idx = usable_links(r, cutoff_dbm)
    m = len(idx)
    if m == 0:
        return WifiUpdate(s.copy(), cov.copy(), (), np.zeros(0), np.zeros((0, 0)), 0.0, False)
    h = _h(s, tx, radio, a, t, idx)
    H = _jacobian(s, tx, a, t, idx)
    nu = r[list(idx)] - h
    finite_result(nu, "rssi_dbm", "the innovation")
    if not math.isfinite(sigma * sigma):
        raise NonFiniteError("link_sigma_db", "value too large: its square overflows float64")
    Rm = sigma * sigma * np.eye(m)
    HP = H @ cov
    S = HP @ H.T + Rm
    S = 0.5 * (S + S.T)
    finite_result(S, "P", "H P H^T + R")
    try:
        factor = linalg.cho_factor(S, lower=True)
    except linalg.LinAlgError:
        raise DegenerateGeometryError(
            "link_sigma_db", "H P H^T + R is not positive definite"
        ) from None
    sol = linalg.cho_solve(factor, np.column_stack([HP, nu]))
    Lt, s_inv_nu = sol[:, :n], sol[:, n]  # L^T = S^-1 H P
    nis = float(nu @ s_inv_nu)
    if not math.isfinite(nis):
        raise NonFiniteError("rssi_dbm", "value too large: the NIS is not finite in float64")
    if gate is not None and nis >= gate * gate:
        return WifiUpdate(s.copy(), cov.copy(), idx, nu, S, nis, False)
    L = Lt.T
    x_new = s + L @ nu
    x_new[ekf.ORIENTATION] = ekf.wrap_angle(x_new[ekf.ORIENTATION])
    A = np.eye(n) - L @ H
    P_new = A @ cov @ A.T + (L @ Rm) @ L.T  # Joseph form: PSD for any gain
    finite_result(x_new, "rssi_dbm", "the updated state")
    finite_result(P_new, "P", "the updated covariance")
    return WifiUpdate(x_new, 0.5 * (P_new + P_new.T), idx, nu, S, nis, True)


# ---------------------------------------------------- the common-mode bias (not in thesis)


@dataclass(frozen=True)
class BiasModel:
    """First-order Gauss-Markov common-mode shadowing ``b`` [dB]. Not in the thesis.

    ``db = -b / tau dt + dw`` with stationary std ``sigma_db``; exact discretization over
    ``dt``: ``b_k = phi b_{k-1} + w``, ``phi = exp(-dt / tau)``,
    ``q = sigma_db^2 (1 - phi^2)`` (:meth:`transition`).

    - ``tau -> 0``: ``phi = 0``, ``q = sigma^2``: a fresh draw every epoch (Listing B.2's
      ``noise[0]``, errata R4).
    - ``tau = inf``: the random-walk limit at fixed driving intensity ``2 sigma^2 / tau``,
      given as ``diffusion_db2_per_s`` (``q = diffusion dt``, ``phi = 1``); with diffusion
      0 a random constant (a miscalibrated transmit power). ``sigma_db`` is then the prior
      std of ``b`` (:func:`augment`).
    """

    tau: float
    sigma_db: float
    diffusion_db2_per_s: float = 0.0

    def __post_init__(self) -> None:
        tau = as_array(self.tau, "tau", (), finite=False)
        if math.isnan(float(tau)) or float(tau) <= 0.0:
            raise InvalidArgumentError(
                "tau", f"must be > 0 (inf for a random walk), got {self.tau!r}"
            )
        as_positive(self.sigma_db, "sigma_db", allow_zero=True)
        q = as_positive(self.diffusion_db2_per_s, "diffusion_db2_per_s", allow_zero=True)
        if math.isfinite(float(tau)) and q != 0.0:
            raise InvalidArgumentError(
                "diffusion_db2_per_s", "only for tau = inf (a finite tau sets q from sigma_db)"
            )

    def transition(self, dt: float) -> tuple[float, float]:
        """``(phi, q)`` of one step of ``dt`` >= 0 seconds (see the class)."""
        step = as_positive(dt, "dt", allow_zero=True)
        if math.isinf(self.tau):
            return 1.0, self.diffusion_db2_per_s * step
        phi = math.exp(-step / self.tau)
        # -expm1(-2 dt / tau) is 1 - phi^2 without cancellation for dt << tau
        return phi, self.sigma_db**2 * -math.expm1(-2.0 * step / self.tau)


def augment(
    x: ArrayLike, P: ArrayLike, bias: BiasModel, b0: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """The 16-entry state ``(x, b0)`` and covariance ``diag(P, sigma_db^2)``. Not in the thesis.

    ``b`` starts uncorrelated with the 15 entries of eq 6.10 at its stationary (prior)
    variance ``bias.sigma_db^2`` (which must then be > 0, else ``b`` is known exactly).
    """
    s = as_array(x, "x", (ekf.STATE_SIZE,))
    cov = _covariance(P, "P", ekf.STATE_SIZE)
    bias = _bias_model(bias)
    b = as_scalar(b0, "b0")
    xa = np.append(s, b)
    Pa = np.zeros((AUGMENTED_STATE_SIZE, AUGMENTED_STATE_SIZE))
    Pa[:15, :15] = cov
    Pa[BIAS_INDEX, BIAS_INDEX] = bias.sigma_db**2
    return xa, Pa


def predict_augmented(
    x: ArrayLike,
    P: ArrayLike,
    dt: float,
    Q: ArrayLike,
    bias: BiasModel,
    *,
    q_convention: ekf.QConvention,
) -> tuple[FloatArray, FloatArray]:
    """Prediction of the 16-entry state (eqs 6.5-6.6 for the 15, Gauss-Markov for b).

    Not in the thesis (the bias). The 15-entry block is :func:`agvloc.reference.ekf.predict` (its
    motion model, ``Q`` of (15, 15) and ``q_convention``); ``b <- phi b`` with
    ``(phi, q) = bias.transition(dt)``; the cross-covariance is ``F P_xb phi`` with ``F``
    :func:`agvloc.reference.ekf.transition_jacobian` at the a-posteriori state, so the whole is
    ``blkdiag(F, phi) P blkdiag(F, phi)^T + blkdiag(Q_k, q)``.
    """
    s = as_array(x, "x", (AUGMENTED_STATE_SIZE,))
    cov = _covariance(P, "P", AUGMENTED_STATE_SIZE)
    phi, q = _bias_model(bias).transition(dt)
    x15, P15 = ekf.predict(s[:15], cov[:15, :15], dt, Q, q_convention=q_convention)
    F = ekf.transition_jacobian(s[:15], dt)
    xa = np.append(x15, phi * s[BIAS_INDEX])
    Pa = np.empty((AUGMENTED_STATE_SIZE, AUGMENTED_STATE_SIZE))
    Pa[:15, :15] = P15
    cross = phi * (F @ cov[:15, BIAS_INDEX])
    Pa[:15, BIAS_INDEX] = cross
    Pa[BIAS_INDEX, :15] = cross
    Pa[BIAS_INDEX, BIAS_INDEX] = phi * phi * cov[BIAS_INDEX, BIAS_INDEX] + q
    return xa, Pa


# ------------------------------------------------------ position-only fix (not in thesis)


class RssiFix(NamedTuple):
    """Result of :func:`rssi_position_fix`: receiver position (3,) [m], the common-mode
    bias [dB] (0 unless estimated), the Gauss-Newton iterations and the used links."""

    position: FloatArray
    bias_db: float
    iterations: int
    links: tuple[int, ...]


def rssi_position_fix(
    rssi_dbm: ArrayLike,
    transmitters: ArrayLike,
    radio: rssi.RadioSpec,
    exponent: float,
    initial: ArrayLike,
    *,
    cutoff_dbm: float,
    known_height: float | None = None,
    estimate_bias: bool = False,
    max_iterations: int = 50,
    tolerance: float = 1e-10,
) -> RssiFix:
    """Receiver position from the RSSI residuals by Gauss-Newton on eq 5.4. Not in the thesis.

    The iterated linearized solution with the analytic Jacobian of
    :func:`rssi_measurement_jacobian` (its position columns, and the ``b`` column with
    ``estimate_bias``): minimizes ``sum_i (z_i - h_i(p, b))^2`` over the usable links, the
    maximum-likelihood fix for equal per-link shadowing. ``known_height`` fixes z (every
    thesis layout is coplanar, errata T2: z is then unobservable to first order).
    Steps are halved until the cost decreases (a damped Gauss-Newton). ``rssi_dbm`` (N,)
    in dBm, NaN for a link not heard (:func:`usable_links`).

    Raises
    ------
    DegenerateGeometryError
        Fewer usable links than unknowns, or a rank-deficient Jacobian (``transmitters``).
    """
    tx = _transmitters(transmitters)
    r = as_array(rssi_dbm, "rssi_dbm", (tx.shape[0],), finite=False)
    radio = _radio(radio)
    a = as_positive(exponent, "exponent")
    p = as_array(initial, "initial", (3,)).copy()
    if known_height is not None:
        p[2] = as_scalar(known_height, "known_height")
    estimate_bias = as_bool(estimate_bias, "estimate_bias")
    max_iterations = as_int(max_iterations, "max_iterations", minimum=0, maximum=MAX_SIZE)
    tolerance = as_positive(tolerance, "tolerance", allow_zero=True)
    idx = usable_links(r, cutoff_dbm)
    cols = [0, 1] if known_height is not None else [0, 1, 2]
    unknowns = len(cols) + int(estimate_bias)
    if len(idx) < unknowns:
        raise DegenerateGeometryError(
            "transmitters", f"{len(idx)} usable links for {unknowns} unknowns"
        )
    z = r[list(idx)]
    theta = np.append(p, 0.0)  # (x, y, z, b)
    free = cols + ([3] if estimate_bias else [])

    def state(th: FloatArray) -> FloatArray:
        s = np.zeros(AUGMENTED_STATE_SIZE)
        s[:3], s[BIAS_INDEX] = th[:3], th[3]
        return s

    def residual(th: FloatArray) -> FloatArray:
        return z - _h(state(th), tx, radio, a, np.zeros(3), idx)

    res = residual(theta)
    finite_result(res, "rssi_dbm", "the residual of eq 5.4")
    cost = float(res @ res)
    if not math.isfinite(cost):
        raise NonFiniteError("rssi_dbm", "value too large: the squared residual overflows")
    it = 0
    while it < max_iterations:
        it += 1
        J = _jacobian(state(theta), tx, a, np.zeros(3), idx)
        A = J[:, [0, 1, 2, BIAS_INDEX]][:, free]
        if np.linalg.matrix_rank(A) < len(free):
            raise DegenerateGeometryError("transmitters", "the RSSI Jacobian is rank deficient")
        # z - h ~ A dtheta
        step = np.asarray(np.linalg.lstsq(A, res, rcond=None)[0], dtype=np.float64)
        trial, new_res, new_cost = _damped_step(theta, free, step, cost, residual)
        if new_cost > cost or new_res is None:
            break
        moved = float(np.max(np.abs(trial - theta)))
        theta, res, cost = trial, new_res, new_cost
        if moved < tolerance * max(1.0, float(np.max(np.abs(theta)))):
            break
    finite_result(theta, "initial", "the fix")
    return RssiFix(theta[:3].copy(), float(theta[3]), it, idx)


def _damped_step(
    theta: FloatArray,
    free: list[int],
    step: FloatArray,
    cost: float,
    residual: Callable[[FloatArray], FloatArray],
) -> tuple[FloatArray, FloatArray | None, float]:
    """One damped Gauss-Newton step: ``step`` halved until the cost does not increase, or
    until it is below 1e-6 of the full step. Returns the trial point, its residual and cost;
    the cost is infinite (and the residual ``None``) where the step leaves the model's
    domain (onto a transmitter, or to an overflow)."""
    lam = 1.0
    while True:
        trial = theta.copy()
        trial[free] += lam * step
        new_res: FloatArray | None
        try:
            new_res = residual(trial)
        except (DegenerateGeometryError, NonFiniteError):  # onto a transmitter, or off
            new_res = None
        new_cost = math.inf if new_res is None else float(new_res @ new_res)
        if math.isnan(new_cost):
            new_res, new_cost = None, math.inf
        if new_cost <= cost or lam < 1e-6:
            return trial, new_res, new_cost
        lam *= 0.5


# ------------------------------------------------------------- bounds (not in the thesis)


def rssi_fisher_information(
    transmitters: ArrayLike,
    position: ArrayLike,
    exponent: float,
    sigma_db: float,
    *,
    common_mode_sigma_db: float = 0.0,
) -> FloatArray:
    """Fisher information (3, 3) of the receiver position from one epoch of RSSI [1/m^2].

    Not from the thesis (Patwari et al. 2003 for the per-link form). With
    ``G = dh/dp`` (rows ``-(10 a / ln 10) (p - B_i)^T / d_i^2``) and the reading
    covariance ``C = sigma_db^2 I + common_mode_sigma_db^2 1 1^T`` (Listing B.2's shared
    draw, white from epoch to epoch, marginalized)::

        J = G^T C^-1 G

    With ``common_mode_sigma_db = 0`` this is ``(10 a / (ln 10 sigma))^2 sum_i u_i u_i^T /
    d_i^2``, the inverse of :func:`agvloc.reference.trilateration.crlb`.
    """
    tx = _transmitters(transmitters)
    p = as_array(position, "position", (3,))
    a = as_positive(exponent, "exponent")
    s = as_positive(sigma_db, "sigma_db")
    c = as_positive(common_mode_sigma_db, "common_mode_sigma_db", allow_zero=True)
    diff = p - tx
    d2 = np.sum(diff * diff, axis=1)
    if np.any(d2 < _MIN_DISTANCE**2):
        raise InvalidArgumentError("position", "coincides with a transmitter")
    G = -(10.0 * a / _LN10) * diff / d2[:, None]
    finite_result(G, "exponent", "dh/dp")
    if not math.isfinite(s * s):
        raise NonFiniteError("sigma_db", "value too large: its square overflows float64")
    if not math.isfinite(c * c):
        raise NonFiniteError(
            "common_mode_sigma_db", "value too large: its square overflows float64"
        )
    m = tx.shape[0]
    C = s * s * np.eye(m) + c * c * np.ones((m, m))
    try:
        J = np.asarray(G.T @ np.linalg.solve(C, G), dtype=np.float64)
    except np.linalg.LinAlgError:  # sigma_db**2 underflows to 0
        raise DegenerateGeometryError(
            "sigma_db", "the reading covariance is singular in float64 (sigma_db too small)"
        ) from None
    finite_result(J, "sigma_db", "the Fisher information")
    return J


def constant_velocity_model(
    dt: float, acceleration_psd: float, dims: int = 2
) -> tuple[FloatArray, FloatArray]:
    """``(F, Q)`` of the discrete white-noise-acceleration model, state ``(p, v)``.

    Not from the thesis (Bar-Shalom, Li and Kirubarajan 2001, sec. 6.2.2): ``F = [[I, dt
    I], [0, I]]``, ``Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]`` with ``q``
    [m^2/s^3] the acceleration's power spectral density; ``dims`` position axes (2 or 3).
    """
    step = as_positive(dt, "dt")
    q = as_positive(acceleration_psd, "acceleration_psd")
    dims = as_int(dims, "dims")
    if dims not in (2, 3):
        raise InvalidArgumentError("dims", f"must be 2 or 3, got {dims!r}")
    try:
        cubed = step**3
    except OverflowError:  # a Python float raises instead of giving inf
        raise NonFiniteError("dt", "value too large: dt**3 is beyond float64") from None
    eye = np.eye(dims)
    F = np.block([[eye, step * eye], [np.zeros((dims, dims)), eye]])
    Q = q * np.block([[cubed / 3 * eye, step**2 / 2 * eye], [step**2 / 2 * eye, step * eye]])
    finite_result(Q, "acceleration_psd", "Q")
    return F, Q


def posterior_crb(
    J0: ArrayLike, F: ArrayLike, Q: ArrayLike, measurement_information: ArrayLike
) -> FloatArray:
    """Recursive posterior Cramer-Rao bound (Tichavsky et al. 1998). Not from the thesis.

    For ``x_{k+1} = F_k x_k + w``, ``w ~ N(0, Q)`` (Q positive definite) and measurements
    of information ``J_z,k+1`` (e.g. :func:`rssi_fisher_information` at the true position,
    placed in the position block, or ``H^T R^-1 H`` of :func:`rssi_measurement_jacobian`
    at the true state)::

        D11 = F^T Q^-1 F,  D12 = -F^T Q^-1 = D21^T,  D22 = Q^-1 + J_z,k+1
        J_{k+1} = D22 - D21 (J_k + D11)^-1 D12

    ``J0`` (n, n) the prior information, ``F`` (n, n) or one per step (K, n, n) (for the
    moving 15-state vehicle: :func:`agvloc.reference.ekf.transition_jacobian` along the true
    trajectory), ``Q`` (n, n), ``measurement_information`` (K, n, n). Returns ``J_1 ..
    J_K`` (K, n, n); ``inv(J_k)`` bounds the covariance of any estimator at step k.

    For a linear-Gaussian model it is the Kalman filter's own information matrix along the
    true trajectory. With the RSSI links and the nonlinear motion model it is the usual
    approximation: ``F_k`` and ``J_z`` at the true (or nominal) states instead of their
    expectations over the states' distribution, tight when the posterior is concentrated;
    it ignores the cut-off's censoring. Numerically the recursion subtracts numbers of the
    size of ``Q^-1``: with ``Q`` many orders of magnitude below the bound itself, digits are
    lost (a relative ``eps / (Q J)``).
    """
    J = as_array(J0, "J0", (None, None))
    n = J.shape[0]
    if J.shape != (n, n):
        raise ShapeError("J0", f"expected a square matrix, got {J.shape}")
    J = _covariance(J, "J0", n)  # information: symmetric PSD (0 is no prior information)
    Jz = as_array(measurement_information, "measurement_information", (None, n, n))
    for Jk in Jz:
        _covariance(Jk, "measurement_information", n)
    Fm = as_array(F, "F", (..., n, n))
    if Fm.ndim == 2:
        Fm = np.broadcast_to(Fm, Jz.shape)
    elif Fm.shape != Jz.shape:
        raise ShapeError("F", f"expected ({n}, {n}) or {Jz.shape}, got {Fm.shape}")
    Qm = _covariance(Q, "Q", n)
    try:
        np.linalg.cholesky(Qm)
    except np.linalg.LinAlgError:
        raise DegenerateGeometryError("Q", "not positive definite (use Q > 0)") from None
    Qi = linalg.inv(Qm)
    out = np.empty_like(Jz)
    for k in range(Jz.shape[0]):
        D11 = Fm[k].T @ Qi @ Fm[k]
        D12 = -Fm[k].T @ Qi
        J = Qi + Jz[k] - D12.T @ np.linalg.solve(J + D11, D12)
        J = 0.5 * (J + J.T)
        out[k] = J
    finite_result(out, "Q", "the bound's information")
    return out
