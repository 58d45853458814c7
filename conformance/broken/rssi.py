"""Broken ``rssi`` implementations (thesis 5.1, eqs 5.1-5.5, and the cut-off of 5.2.1)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference


def _a(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _p0_dbm(frequency: Any, tx_power_dbm: Any, tx_gain_dbi: Any, rx_gain_dbi: Any) -> float:
    """The constant of eq 5.4 (the RSSI at 1 m), right."""
    lam = 299_792_458.0 / float(frequency)
    return (
        float(tx_power_dbm)
        + float(tx_gain_dbi)
        + float(rx_gain_dbi)
        + 20 * math.log10(lam)
        - 20 * math.log10(4 * math.pi)
    )


class _Rssi(BrokenReference):
    claims = ("rssi",)


class PrintedEq53Dbw(_Rssi):
    """Eq 5.3 as printed: P(dBm) = 10 log10 P(W), which is dBW (30 dB off)."""

    def watts_to_dbm(self, power: Any) -> dict:
        self.reference("watts_to_dbm", power=power)  # keep the reference's input checks
        return {"power_dbm": 10 * np.log10(_a(power))}

    def dbm_to_watts(self, power_dbm: Any) -> dict:
        self.reference("dbm_to_watts", power_dbm=power_dbm)
        return {"power": 10 ** (_a(power_dbm) / 10)}


class DbiGainsUsedAsLinear(_Rssi):
    """A dB/linear mix-up: the dBi gains of eq 5.4 converted again, as if linear."""

    def received_power(
        self,
        distance: Any,
        frequency: Any,
        tx_power_dbm: Any,
        tx_gain_dbi: Any,
        rx_gain_dbi: Any,
        exponent: Any,
        shadowing_db: Any,
    ) -> dict:
        good = self.reference(
            "received_power",
            distance=distance,
            frequency=frequency,
            tx_power_dbm=tx_power_dbm,
            tx_gain_dbi=tx_gain_dbi,
            rx_gain_dbi=rx_gain_dbi,
            exponent=exponent,
            shadowing_db=shadowing_db,
        )
        gt, gr = float(tx_gain_dbi), float(rx_gain_dbi)
        wrong = 10 * math.log10(gt) + 10 * math.log10(gr) if gt > 0 and gr > 0 else 0.0
        return {"rssi_dbm": _a(good["rssi_dbm"]) - gt - gr + wrong}


class NaturalLogInEq54(_Rssi):
    """Eq 5.4 with ln(d) in place of log10(d)."""

    def received_power(
        self,
        distance: Any,
        frequency: Any,
        tx_power_dbm: Any,
        tx_gain_dbi: Any,
        rx_gain_dbi: Any,
        exponent: Any,
        shadowing_db: Any,
    ) -> dict:
        self.reference(
            "received_power",
            distance=distance,
            frequency=frequency,
            tx_power_dbm=tx_power_dbm,
            tx_gain_dbi=tx_gain_dbi,
            rx_gain_dbi=rx_gain_dbi,
            exponent=exponent,
            shadowing_db=shadowing_db,
        )
        p0 = _p0_dbm(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
        rssi = p0 - _a(shadowing_db) - 10 * float(exponent) * np.log(_a(distance))
        return {"rssi_dbm": rssi}


class NaturalLogInEq55(_Rssi):
    """Eq 5.5 inverted with e in place of 10: d = exp((P0 - RSSI) / (10 a))."""

    def distance_from_rssi(
        self,
        rssi_dbm: Any,
        frequency: Any,
        tx_power_dbm: Any,
        tx_gain_dbi: Any,
        rx_gain_dbi: Any,
        exponent: Any,
    ) -> dict:
        self.reference(
            "distance_from_rssi",
            rssi_dbm=rssi_dbm,
            frequency=frequency,
            tx_power_dbm=tx_power_dbm,
            tx_gain_dbi=tx_gain_dbi,
            rx_gain_dbi=rx_gain_dbi,
            exponent=exponent,
        )
        p0 = _p0_dbm(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
        return {"distance": np.exp((p0 - _a(rssi_dbm)) / (10 * float(exponent)))}


class SignFlipInEq55(_Rssi):
    """Eq 5.5 with the exponent's sign flipped: d = 10^((RSSI - P0) / (10 a))."""

    def distance_from_rssi(
        self,
        rssi_dbm: Any,
        frequency: Any,
        tx_power_dbm: Any,
        tx_gain_dbi: Any,
        rx_gain_dbi: Any,
        exponent: Any,
    ) -> dict:
        self.reference(
            "distance_from_rssi",
            rssi_dbm=rssi_dbm,
            frequency=frequency,
            tx_power_dbm=tx_power_dbm,
            tx_gain_dbi=tx_gain_dbi,
            rx_gain_dbi=rx_gain_dbi,
            exponent=exponent,
        )
        p0 = _p0_dbm(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
        return {"distance": 10 ** ((_a(rssi_dbm) - p0) / (10 * float(exponent)))}


class NonStrictCutoff(_Rssi):
    """The cut-off read as RSSI >= cutoff (Listing B.2 tests r > -75)."""

    def usable_transmitters(self, rssi_dbm: Any, cutoff_dbm: Any) -> dict:
        self.reference("usable_transmitters", rssi_dbm=rssi_dbm, cutoff_dbm=cutoff_dbm)
        return {"usable": (_a(rssi_dbm) >= float(cutoff_dbm)).tolist()}


BROKEN = [
    Broken(
        "agvloc.conformance.broken.rssi:PrintedEq53Dbw",
        "rssi",
        ("5.3",),
        "eq 5.3 as printed: dBW for dBm",
    ),
    Broken(
        "agvloc.conformance.broken.rssi:DbiGainsUsedAsLinear",
        "rssi",
        ("5.4",),
        "dBi gains converted to dB again in eq 5.4",
    ),
    Broken(
        "agvloc.conformance.broken.rssi:NaturalLogInEq54",
        "rssi",
        ("5.4",),
        "ln for log10 in eq 5.4",
    ),
    Broken(
        "agvloc.conformance.broken.rssi:NaturalLogInEq55",
        "rssi",
        ("5.5",),
        "ln for log10 in eq 5.5",
    ),
    Broken(
        "agvloc.conformance.broken.rssi:SignFlipInEq55", "rssi", ("5.5",), "sign flip in eq 5.5"
    ),
    Broken(
        "agvloc.conformance.broken.rssi:NonStrictCutoff",
        "rssi",
        ("5.2.1",),
        "RSSI >= cutoff instead of >",
    ),
]
