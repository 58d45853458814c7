"""Reference adapter for the ``rssi`` capability (thesis 5.1, eqs 5.1-5.5).

The protocol passes the radio as four numbers (frequency [Hz], Pt [dBm], Gt and
Gr [dBi]) and the path loss exponent separately; every operation takes lists of
N values (links), never a bare scalar, except the radio's own numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.reference import rssi
from agvloc.reference.validation import as_array

CAPABILITY = "rssi"


def _list(value: Any, name: str) -> np.ndarray:
    return as_array(value, name, (None,), finite=False)


def _radio(frequency: Any, tx_power_dbm: Any, tx_gain_dbi: Any, rx_gain_dbi: Any) -> Any:
    return rssi.RadioSpec(
        frequency=frequency,
        tx_power_dbm=tx_power_dbm,
        tx_gain_dbi=tx_gain_dbi,
        rx_gain_dbi=rx_gain_dbi,
    )


def wavelength(frequency: Any) -> dict:
    return {"wavelength": rssi.wavelength(frequency)}


def watts_to_dbm(power: Any) -> dict:
    return {"power_dbm": rssi.watts_to_dbm(_list(power, "power"))}


def dbm_to_watts(power_dbm: Any) -> dict:
    return {"power": rssi.dbm_to_watts(_list(power_dbm, "power_dbm"))}


def gain_to_dbi(gain: Any) -> dict:
    return {"gain_dbi": rssi.gain_to_dbi(_list(gain, "gain"))}


def dbi_to_gain(gain_dbi: Any) -> dict:
    return {"gain": rssi.dbi_to_gain(_list(gain_dbi, "gain_dbi"))}


def friis_ratio(distance: Any, frequency: Any, gain_tx: Any, gain_rx: Any) -> dict:
    d = _list(distance, "distance")
    return {"ratio": rssi.friis_received_power_ratio(d, frequency, gain_tx, gain_rx)}


def log_distance_ratio(
    distance: Any, frequency: Any, exponent: Any, gain_tx: Any, gain_rx: Any
) -> dict:
    d = _list(distance, "distance")
    return {
        "ratio": rssi.log_distance_received_power_ratio(d, frequency, exponent, gain_tx, gain_rx)
    }


def received_power(
    distance: Any,
    frequency: Any,
    tx_power_dbm: Any,
    tx_gain_dbi: Any,
    rx_gain_dbi: Any,
    exponent: Any,
    shadowing_db: Any,
) -> dict:
    d = _list(distance, "distance")
    x = as_array(shadowing_db, "shadowing_db", (d.shape[0],), finite=False)
    radio = _radio(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
    return {"rssi_dbm": rssi.received_power_dbm(d, radio, exponent, x)}


def distance_from_rssi(
    rssi_dbm: Any,
    frequency: Any,
    tx_power_dbm: Any,
    tx_gain_dbi: Any,
    rx_gain_dbi: Any,
    exponent: Any,
) -> dict:
    r = _list(rssi_dbm, "rssi_dbm")
    radio = _radio(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
    return {"distance": rssi.distance_from_rssi(r, radio, exponent)}


def usable_transmitters(rssi_dbm: Any, cutoff_dbm: Any) -> dict:
    # the Python API calls the readings ``rssi``; the protocol ``rssi_dbm``
    r = as_array(rssi_dbm, "rssi_dbm", (None,))
    return {"usable": rssi.usable_transmitters(r, cutoff_dbm)}
