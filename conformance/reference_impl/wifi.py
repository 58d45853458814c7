"""Reference adapter for the ``wifi_ekf`` capability: RSSI links fused directly in the EKF.

Not in the thesis (issue 14; :mod:`agvloc.reference.wifi_ekf`). The protocol passes the radio
as four numbers (frequency [Hz], Pt [dBm], Gt and Gr [dBi]) like the ``rssi``
capability, the state as 15 entries (eq 6.10) or 16 (the common-mode shadowing ``b``
last), and the links of ``h`` and ``H`` as explicit transmitter indices.
"""

from __future__ import annotations

from typing import Any

from agvloc.reference import rssi, wifi_ekf

CAPABILITY = "wifi_ekf"


def _radio(frequency: Any, tx_power_dbm: Any, tx_gain_dbi: Any, rx_gain_dbi: Any) -> Any:
    return rssi.RadioSpec(
        frequency=frequency,
        tx_power_dbm=tx_power_dbm,
        tx_gain_dbi=tx_gain_dbi,
        rx_gain_dbi=rx_gain_dbi,
    )


def rssi_measurement(
    x: Any,
    transmitters: Any,
    frequency: Any,
    tx_power_dbm: Any,
    tx_gain_dbi: Any,
    rx_gain_dbi: Any,
    exponent: Any,
    t_r_v: Any,
    links: Any,
) -> dict:
    radio = _radio(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
    return {"rssi_dbm": wifi_ekf.rssi_measurement(x, transmitters, radio, exponent, t_r_v, links)}


def rssi_measurement_jacobian(
    x: Any,
    transmitters: Any,
    frequency: Any,
    tx_power_dbm: Any,
    tx_gain_dbi: Any,
    rx_gain_dbi: Any,
    exponent: Any,
    t_r_v: Any,
    links: Any,
) -> dict:
    radio = _radio(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
    return {"H": wifi_ekf.rssi_measurement_jacobian(x, transmitters, radio, exponent, t_r_v, links)}


def wifi_ekf_update(
    x: Any,
    P: Any,
    rssi_dbm: Any,
    transmitters: Any,
    frequency: Any,
    tx_power_dbm: Any,
    tx_gain_dbi: Any,
    rx_gain_dbi: Any,
    exponent: Any,
    t_r_v: Any,
    cutoff_dbm: Any,
    link_sigma_db: Any,
    shadowing: Any,
    gate: Any,
) -> dict:
    radio = _radio(frequency, tx_power_dbm, tx_gain_dbi, rx_gain_dbi)
    res = wifi_ekf.wifi_update(
        x,
        P,
        rssi_dbm,
        transmitters,
        radio,
        exponent,
        t_r_v,
        cutoff_dbm=cutoff_dbm,
        link_sigma_db=link_sigma_db,
        shadowing=shadowing,
        gate=gate,
    )
    return {
        "x": res.x,
        "P": res.P,
        "links": list(res.links),
        "innovation": res.innovation,
        "S": res.S,
        "nis": float(res.nis),
        "accepted": bool(res.accepted),
    }
