"""The RSSI propagation model of thesis section 5.1 (eqs 5.1-5.5).

Giacomazzo (Padova 2020) turns the received signal strength of a Wi-Fi beacon
into a distance with the free-space Friis equation (eq 5.1) generalised by a
path loss exponent ``a`` (eq 5.2), written in decibels (eqs 5.3-5.4) with
log-normal shadowing ``x ~ N(0, sigma^2)`` and inverted for the distance
(eq 5.5).

Conventions
-----------
- SI units throughout: distances in metres, frequencies in hertz, powers in
  watts in the linear forms; logarithmic powers in dBm (decibel-milliwatt),
  gains in dBi, losses and shadowing in dB.
- The log-distance model (eq 5.2 and everything after it) has its reference
  distance at ``d0 = 1 m``: at one metre every exponent gives the free-space
  value. The model is not valid below ``d0`` (near field), which is why an
  RSSI above the one-metre power is reported instead of turned into a
  distance (:func:`distance_from_rssi`).
- Shadowing enters with a minus sign, ``RSSI = ... - x`` (eq 5.4 and Listing
  B.2, ``- noise[0]``), so a positive draw weakens the link.

Departures from the print
-------------------------
- Eq 5.3 prints ``P(dBm) = 10 log10 P(W)``; that is dBW. The dBm value is
  ``10 log10(P / 1 mW) = 10 log10 P(W) + 30``, as Table 7.5's own
  "50 [dBm] = 100 [W]" shows. :func:`watts_to_dbm` uses the correct form.
- The path loss exponent of the chapter 8 experiments is never printed, so the
  :func:`thesis_radio` preset carries none: every function that needs it takes
  it as an argument.
- Listing B.2 draws one shadowing value per epoch and reuses it for every
  transmitter (``noise[0]``); the usual model, and the one the Cramer-Rao bound
  of :mod:`agvloc.reference.trilateration` assumes, draws one per link. Both are
  offered by :func:`draw_shadowing`, and the caller must choose.

Independent checks live in ``tests/test_rssi.py``: the published values of the
ns-3 network simulator's own propagation-loss tests (Friis and log-distance)
and the thesis's Table 7.5 ("50 dBm = 100 W").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import MAX_SIZE, as_array, as_bool, as_positive, as_rng, as_scalar

__all__ = [
    "CUTOFF_MOVING_DBM",
    "CUTOFF_STATIONARY_DBM",
    "REFERENCE_DISTANCE",
    "SPEED_OF_LIGHT",
    "THESIS_SHADOWING_SIGMA_DB",
    "RadioSpec",
    "RangeReadings",
    "dbi_to_gain",
    "dbm_to_watts",
    "distance_from_rssi",
    "draw_shadowing",
    "friis_received_power_ratio",
    "gain_to_dbi",
    "log_distance_received_power_ratio",
    "ranges_from_rssi",
    "received_power_dbm",
    "thesis_radio",
    "usable_transmitters",
    "watts_to_dbm",
    "wavelength",
]

#: Speed of light in vacuum, m/s (exact by the SI definition of the metre).
SPEED_OF_LIGHT = 299_792_458.0

#: Reference distance of the log-distance model (eq 5.2 divides by ``d^a`` with
#: d in metres, so the model is anchored at 1 m).
REFERENCE_DISTANCE = 1.0

#: RSSI cut-off of the stationary experiments (thesis 5.2.1 and 8.2.1): only
#: transmitters received above -85 dBm are used.
CUTOFF_STATIONARY_DBM = -85.0

#: RSSI cut-offs of the two moving experiments (thesis 8.2.2, Tables 8.9 and
#: 8.10). Listing B.2 prints the -75 dBm one.
CUTOFF_MOVING_DBM = (-80.0, -75.0)

#: Standard deviation of the log-normal shadowing in Listing B.2
#: (``np.random.normal(0, 6, 1)``), dB.
THESIS_SHADOWING_SIGMA_DB = 6.0

ShadowingMode = Literal["per_link", "per_epoch"]


def _positive_array(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as a finite float64 array whose every entry is > 0."""
    arr = as_array(value, name)
    if np.any(arr <= 0):
        bad = arr[arr <= 0].flat[0]
        raise InvalidArgumentError(name, f"every entry must be positive, got {float(bad)!r}")
    return arr


def _out(arr: NDArray[np.float64], name: str) -> Any:
    """A 0-d result as a numpy float scalar, anything else as the array.

    Raises :class:`InvalidArgumentError` naming ``name`` (the input that drove
    it there) when the result over- or underflows to a non-finite value.
    """
    if not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(name, "the result overflows float64 (value out of range)")
    return arr[()]


def _scalar_wavelength(frequency: object) -> float:
    """``c / f`` for one positive frequency, or a typed error naming ``frequency``."""
    lam = SPEED_OF_LIGHT / as_positive(frequency, "frequency")
    if not math.isfinite(lam):
        raise InvalidArgumentError("frequency", "too small: the wavelength overflows")
    return lam


def wavelength(frequency: ArrayLike) -> Any:
    """Carrier wavelength ``lambda = c / f`` in metres (thesis 5.1, below eq 5.1).

    ``frequency`` in hertz, positive; any shape.
    """
    f = _positive_array(frequency, "frequency")
    with np.errstate(over="ignore"):
        lam = SPEED_OF_LIGHT / f
    return _out(lam, "frequency")


def watts_to_dbm(power: ArrayLike) -> Any:
    """Power in dBm from watts: ``10 log10(P / 1 mW)`` (eq 5.3, corrected).

    The thesis prints ``P(dBm) = 10 log10 P(W)``, which is dBW; the milliwatt
    reference adds 30 dB (Table 7.5: 100 W = 50 dBm). ``power`` must be > 0.
    """
    p = _positive_array(power, "power")
    return _out(10.0 * np.log10(p) + 30.0, "power")


def dbm_to_watts(power_dbm: ArrayLike) -> Any:
    """Power in watts from dBm: ``1 mW * 10^(P_dBm / 10)`` (inverse of eq 5.3)."""
    p = as_array(power_dbm, "power_dbm")
    with np.errstate(over="ignore"):
        watts = 1e-3 * np.power(10.0, p / 10.0)
    return _out(watts, "power_dbm")


def gain_to_dbi(gain: ArrayLike) -> Any:
    """Antenna gain in dBi from a linear gain: ``10 log10 G`` (eq 5.3). ``gain`` > 0."""
    g = _positive_array(gain, "gain")
    return _out(10.0 * np.log10(g), "gain")


def dbi_to_gain(gain_dbi: ArrayLike) -> Any:
    """Linear antenna gain from dBi: ``10^(G_dBi / 10)`` (inverse of eq 5.3)."""
    g = as_array(gain_dbi, "gain_dbi")
    with np.errstate(over="ignore"):
        linear = np.power(10.0, g / 10.0)
    return _out(linear, "gain_dbi")


def friis_received_power_ratio(
    distance: ArrayLike, frequency: float, gain_tx: float = 1.0, gain_rx: float = 1.0
) -> Any:
    """Free-space Friis ratio ``Pr/Pt = Gt Gr (lambda / (4 pi d))^2`` (eq 5.1).

    Linear units: ``distance`` in metres (> 0, any shape), ``frequency`` in
    hertz, ``gain_tx`` and ``gain_rx`` linear (not dBi), > 0.
    """
    d = _positive_array(distance, "distance")
    lam = _scalar_wavelength(frequency)
    gt = as_positive(gain_tx, "gain_tx")
    gr = as_positive(gain_rx, "gain_rx")
    with np.errstate(over="ignore", under="ignore"):
        ratio = gt * gr * (lam / (4.0 * math.pi * d)) ** 2
    return _out(ratio, "distance")


def log_distance_received_power_ratio(
    distance: ArrayLike,
    frequency: float,
    exponent: float,
    gain_tx: float = 1.0,
    gain_rx: float = 1.0,
) -> Any:
    """Modified Friis ratio ``Pr/Pt = Gt Gr / d^a (lambda / (4 pi))^2`` (eq 5.2).

    ``d`` in metres, so the model is anchored at the 1 m reference distance
    (:data:`REFERENCE_DISTANCE`); ``exponent`` is the path loss exponent
    ``a > 0`` (2 is free space, eq 5.1; the thesis quotes 2 to 6).
    """
    d = _positive_array(distance, "distance")
    a = as_positive(exponent, "exponent")
    lam = _scalar_wavelength(frequency)
    gt = as_positive(gain_tx, "gain_tx")
    gr = as_positive(gain_rx, "gain_rx")
    with np.errstate(over="ignore", under="ignore", divide="ignore"):
        ratio = gt * gr / d**a * (lam / (4.0 * math.pi)) ** 2
    return _out(ratio, "distance")


@dataclass(frozen=True)
class RadioSpec:
    """A transmitter/receiver pair of the RSSI model (eq 5.4).

    Attributes
    ----------
    frequency:
        Carrier frequency, Hz.
    tx_power_dbm:
        Transmitted power ``Pt``, dBm.
    tx_gain_dbi, rx_gain_dbi:
        Antenna gains ``Gt`` and ``Gr``, dBi.

    The path loss exponent is deliberately not part of the radio: it describes
    the environment, and the thesis never prints the one it used.
    """

    frequency: float
    tx_power_dbm: float
    tx_gain_dbi: float
    rx_gain_dbi: float

    def __post_init__(self) -> None:
        _scalar_wavelength(self.frequency)
        as_scalar(self.tx_power_dbm, "tx_power_dbm")
        as_scalar(self.tx_gain_dbi, "tx_gain_dbi")
        as_scalar(self.rx_gain_dbi, "rx_gain_dbi")

    @property
    def wavelength(self) -> float:
        """``lambda = c / f``, metres."""
        return SPEED_OF_LIGHT / self.frequency

    @property
    def reference_power_dbm(self) -> float:
        """RSSI at the 1 m reference distance without shadowing, dBm.

        ``Pt + Gt + Gr + 20 log10(lambda) - 20 log10(4 pi)``: the constant part
        of eq 5.4, the same for every exponent. No RSSI above it can be turned
        into a distance of at least 1 m.
        """
        return (
            self.tx_power_dbm
            + self.tx_gain_dbi
            + self.rx_gain_dbi
            + 20.0 * math.log10(self.wavelength)
            - 20.0 * math.log10(4.0 * math.pi)
        )


def thesis_radio() -> RadioSpec:
    """The Wi-Fi radio of the thesis (Table 7.5), without a path loss exponent.

    2442 MHz, 2.5 dB gain at both ends (Table 7.5 says "dB"; read as dBi, the
    unit eq 5.3 gives gains), 50 dBm = 100 W transmitted power. Table 7.5 also
    gives the 15 Hz signal rate, which is not part of the link budget. The
    exponent of chapter 8 is not printed anywhere in the thesis, so callers
    must pass their own to every function that needs one.
    """
    return RadioSpec(frequency=2442e6, tx_power_dbm=50.0, tx_gain_dbi=2.5, rx_gain_dbi=2.5)


def _check_radio(radio: object) -> None:
    if not isinstance(radio, RadioSpec):
        raise InvalidArgumentError("radio", f"expected a RadioSpec, got {type(radio).__name__}")


def received_power_dbm(
    distance: ArrayLike,
    radio: RadioSpec,
    exponent: float,
    shadowing_db: ArrayLike = 0.0,
) -> Any:
    """RSSI in dBm at ``distance`` (eq 5.4).

    ``RSSI = Pt + Gt + Gr - x + 20 log10(lambda) - 20 log10(4 pi) - 10 a log10(d)``

    ``distance`` in metres (> 0, any shape); ``shadowing_db`` is the draw
    ``x`` (dB), broadcast against ``distance`` (see :func:`draw_shadowing`);
    ``exponent`` is the path loss exponent ``a > 0``.
    """
    _check_radio(radio)
    d = _positive_array(distance, "distance")
    a = as_positive(exponent, "exponent")
    x = as_array(shadowing_db, "shadowing_db")
    try:
        np.broadcast_shapes(d.shape, x.shape)
    except ValueError:
        raise ShapeError(
            "shadowing_db", f"shape {x.shape} does not broadcast against distance {d.shape}"
        ) from None
    with np.errstate(over="ignore", invalid="ignore"):
        rssi = radio.reference_power_dbm - x - 10.0 * a * np.log10(d)
    return _out(rssi, "distance")


def distance_from_rssi(
    rssi_dbm: ArrayLike,
    radio: RadioSpec,
    exponent: float,
    *,
    allow_above_reference: bool = False,
) -> Any:
    """Distance in metres from an RSSI reading (eq 5.5, eq 5.4 inverted with x = 0).

    ``d = 10^((Pt + Gt + Gr - RSSI + 20 log10(lambda) - 20 log10(4 pi)) / (10 a))``

    An RSSI above :attr:`RadioSpec.reference_power_dbm` would mean a distance
    below the model's 1 m reference distance, where eq 5.2 does not hold; it
    raises :class:`~agvloc.reference.errors.InvalidArgumentError` naming ``rssi_dbm``
    unless ``allow_above_reference`` is set (shadowing can lift a near link
    above that power: the formula then returns the sub-metre value).

    Raises
    ------
    NonFiniteError
        NaN or infinite RSSI (a missing reading is not a number: mask it).
    InvalidArgumentError
        Non-positive exponent, or an RSSI above the 1 m power (see above).
    """
    _check_radio(radio)
    allow_above_reference = as_bool(allow_above_reference, "allow_above_reference")
    rssi = as_array(rssi_dbm, "rssi_dbm")
    a = as_positive(exponent, "exponent")
    p0 = radio.reference_power_dbm
    if not allow_above_reference and np.any(rssi > p0):
        worst = float(np.max(rssi))
        raise InvalidArgumentError(
            "rssi_dbm",
            f"{worst:.2f} dBm is above the {p0:.2f} dBm this radio delivers at the "
            f"{REFERENCE_DISTANCE:g} m reference distance (eq 5.5 would give d < 1 m)",
        )
    with np.errstate(over="ignore"):
        d = np.power(10.0, (p0 - rssi) / (10.0 * a))
    return _out(d, "rssi_dbm")


def _is_size(s: object) -> bool:
    return isinstance(s, int | np.integer) and not isinstance(s, bool) and int(s) >= 0


def _shape(shape: object) -> tuple[int, ...]:
    """``shape`` as a non-empty tuple of sizes >= 0, or a typed error naming it."""
    if _is_size(shape):
        out: tuple[int, ...] = (int(shape),)  # type: ignore[call-overload]
    elif isinstance(shape, tuple | list) and len(shape) > 0 and all(_is_size(s) for s in shape):
        out = tuple(int(s) for s in shape)
    else:
        out = ()
    if out and math.prod(out) <= MAX_SIZE:
        return out
    if out:
        raise InvalidArgumentError("shape", f"too large: at most {MAX_SIZE} draws")
    raise InvalidArgumentError(
        "shape", f"must be a size or a non-empty tuple of sizes >= 0, got {shape!r}"
    )


def draw_shadowing(
    shape: int | tuple[int, ...],
    sigma_db: float,
    rng: np.random.Generator | int | None,
    mode: ShadowingMode,
) -> NDArray[np.float64]:
    """Log-normal shadowing draws ``x ~ N(0, sigma_db^2)`` in dB (eq 5.4).

    ``shape`` is ``(..., n_links)``: the last axis runs over transmitters.

    ``mode="per_link"``
        One independent draw per entry: the usual shadowing model and the one
        the Cramer-Rao bound assumes.
    ``mode="per_epoch"``
        One draw per epoch (everything but the last axis) shared by all its
        transmitters, as Listing B.2 does (``noise[0]`` in every link): a
        common-mode error that scales every range by the same factor.

    ``rng`` is a :class:`numpy.random.Generator`, a seed, or None (fresh
    entropy). ``sigma_db`` may be 0 (no shadowing).
    """
    if mode not in ("per_link", "per_epoch"):
        raise InvalidArgumentError("mode", f"must be 'per_link' or 'per_epoch', got {mode!r}")
    sigma = as_positive(sigma_db, "sigma_db", allow_zero=True)
    shp = _shape(shape)
    gen = as_rng(rng)
    if mode == "per_link":
        return gen.normal(0.0, sigma, size=shp)
    per_epoch = gen.normal(0.0, sigma, size=(*shp[:-1], 1))
    return np.repeat(per_epoch, shp[-1], axis=-1)


def usable_transmitters(rssi: ArrayLike, cutoff_dbm: float) -> NDArray[np.bool_]:
    """Mask of the readings strictly above the cut-off (thesis 5.2.1, Listing B.2).

    The thesis uses -85 dBm when stationary (:data:`CUTOFF_STATIONARY_DBM`) and
    -80 / -75 dBm when moving (:data:`CUTOFF_MOVING_DBM`); Listing B.2 tests
    ``r > -75``, so equality is excluded. ``rssi`` in dBm, any shape, finite.
    """
    r = as_array(rssi, "rssi")
    cut = as_scalar(cutoff_dbm, "cutoff_dbm")
    return np.asarray(r > cut)


@dataclass(frozen=True)
class RangeReadings:
    """Ranges from a batch of RSSI readings, with what may be used and why not.

    Attributes
    ----------
    ranges:
        Eq 5.5 distance of every reading, metres (also for unusable ones).
    usable:
        Readings above the cut-off, minus the excluded above-reference ones.
    above_cutoff:
        Readings strictly above the cut-off.
    above_reference:
        Readings above the 1 m reference power (their range is below 1 m).
    """

    ranges: NDArray[np.float64]
    usable: NDArray[np.bool_]
    above_cutoff: NDArray[np.bool_]
    above_reference: NDArray[np.bool_]


def ranges_from_rssi(
    rssi_dbm: ArrayLike,
    radio: RadioSpec,
    exponent: float,
    cutoff_dbm: float,
    *,
    above_reference: Literal["use", "exclude"],
) -> RangeReadings:
    """Eq 5.5 ranges and the usable-link mask for a batch of readings.

    ``rssi_dbm`` has shape ``(..., n_transmitters)``. A reading above the 1 m
    power (possible when shadowing lifts a near link) is either used with its
    sub-metre range (``"use"``) or left out of ``usable`` (``"exclude"``);
    either way it is flagged in :attr:`RangeReadings.above_reference`.
    """
    _check_radio(radio)
    if above_reference not in ("use", "exclude"):
        raise InvalidArgumentError(
            "above_reference", f"must be 'use' or 'exclude', got {above_reference!r}"
        )
    rssi = as_array(rssi_dbm, "rssi_dbm")
    above_cut = usable_transmitters(rssi, cutoff_dbm)
    above_ref = np.asarray(rssi > radio.reference_power_dbm)
    ranges = np.asarray(
        distance_from_rssi(rssi, radio, exponent, allow_above_reference=True), dtype=np.float64
    )
    usable = above_cut & ~above_ref if above_reference == "exclude" else above_cut
    return RangeReadings(ranges, usable, above_cut, above_ref)
