"""Properties of the ``rssi`` capability (thesis 5.1, eqs 5.1-5.5).

Each property compares the implementation with a closed form written out here
with ``math`` (Friis, the log-distance slope, Listing B.2's RSSI formula, the
milliwatt), or with the implementation's own inverse (distance from RSSI at a
distance), never with the reference.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agvloc.conformance.invoke import call_ok
from agvloc.conformance.marks import expect, property_case

CAP = "rssi"
C = 299_792_458.0

distances = st.lists(st.floats(1.0, 1e4), min_size=1, max_size=6)
#: Distances for the round trip through eq 5.5, which rejects an RSSI above the 1 m power: at
#: exactly 1 m the RSSI *is* that power, and whether an implementation's received power comes
#: out a bit above its own 1 m power is rounding (the order of the dB sum), not eq 5.5. 1e-9 m
#: beyond 1 m puts it >= 6e-9 dB below (a >= 1.5), far above the 1e-14 dB rounding of the sum.
distances_beyond_1m = st.lists(st.floats(1.0 + 1e-9, 1e4), min_size=1, max_size=6)
exponents = st.floats(1.5, 6.0)
frequencies = st.floats(1e8, 1e11)
powers_dbm = st.floats(-10.0, 60.0)
gains_dbi = st.floats(-5.0, 15.0)


def _radio(f: float, pt: float, gt: float, gr: float) -> dict:
    return {"frequency": f, "tx_power_dbm": pt, "tx_gain_dbi": gt, "rx_gain_dbi": gr}


@property_case(CAP, "5.5", "distance_inverts_rssi")
@given(d=distances_beyond_1m, a=exponents, f=frequencies, pt=powers_dbm, gt=gains_dbi, gr=gains_dbi)
def test_distance_inverts_rssi(impl, d, a, f, pt, gt, gr):
    radio = _radio(f, pt, gt, gr)
    rssi = call_ok(
        impl,
        "received_power",
        {"distance": d, **radio, "exponent": a, "shadowing_db": [0.0] * len(d)},
    )["rssi_dbm"]
    back = np.asarray(
        call_ok(impl, "distance_from_rssi", {"rssi_dbm": rssi, **radio, "exponent": a})["distance"]
    )
    expect(
        np.allclose(back, d, rtol=1e-9, atol=0),
        "5.5",
        f"distance from the RSSI at {d} m is {back.tolist()} (a = {a})",
    )


@property_case(CAP, "5.4", "received_power_matches_listing_b2")
@given(
    d=distances, a=exponents, pt=powers_dbm, gt=gains_dbi, gr=gains_dbi, x=st.floats(-20.0, 20.0)
)
def test_received_power_closed_form(impl, d, a, pt, gt, gr, x):
    f = 2442e6
    got = call_ok(
        impl,
        "received_power",
        {"distance": d, **_radio(f, pt, gt, gr), "exponent": a, "shadowing_db": [x] * len(d)},
    )
    lam = C / f
    want = [
        pt
        + gt
        + gr
        - x
        + 20 * math.log10(lam)
        - 20 * math.log10(4 * math.pi)
        - 10 * a * math.log10(di)
        for di in d
    ]
    expect(
        np.allclose(got["rssi_dbm"], want, atol=1e-9, rtol=0),
        "5.4",
        f"RSSI {got['rssi_dbm']} differs from eq 5.4 written out: {want}",
    )


@property_case(CAP, "5.1", "friis_matches_closed_form")
@given(d=distances, f=frequencies, g1=st.floats(0.1, 10.0), g2=st.floats(0.1, 10.0))
def test_friis(impl, d, f, g1, g2):
    got = call_ok(
        impl, "friis_ratio", {"distance": d, "frequency": f, "gain_tx": g1, "gain_rx": g2}
    )["ratio"]
    want = [g1 * g2 * (C / f / (4 * math.pi * di)) ** 2 for di in d]
    expect(np.allclose(got, want, rtol=1e-9, atol=0), "5.1", f"Friis {got} is not {want}")


@property_case(CAP, "5.2", "ten_a_db_per_decade")
@given(d=st.floats(1.0, 1e3), a=exponents, f=frequencies)
def test_log_distance_slope(impl, d, a, f):
    got = call_ok(
        impl,
        "log_distance_ratio",
        {"distance": [d, 10 * d], "frequency": f, "exponent": a, "gain_tx": 1.0, "gain_rx": 1.0},
    )
    r = np.asarray(got["ratio"])
    expect(
        math.isclose(r[1] / r[0], 10.0**-a, rel_tol=1e-9),
        "5.2",
        f"a decade of distance changes the ratio by {r[1] / r[0]:.6g}, not 10^-{a:.4g}",
    )
    at_one = call_ok(
        impl,
        "log_distance_ratio",
        {"distance": [1.0], "frequency": f, "exponent": a, "gain_tx": 1.0, "gain_rx": 1.0},
    )["ratio"][0]
    friis = (C / f / (4 * math.pi)) ** 2
    expect(
        math.isclose(at_one, friis, rel_tol=1e-9),
        "5.2",
        f"at the 1 m reference distance the ratio {at_one:.6g} is not Friis' {friis:.6g}",
    )


@property_case(CAP, "5.3", "dbm_is_decibel_milliwatt")
@given(p=st.lists(st.floats(1e-12, 1e4), min_size=1, max_size=5))
def test_watts_to_dbm(impl, p):
    got = call_ok(impl, "watts_to_dbm", {"power": p})["power_dbm"]
    want = [10 * math.log10(x / 1e-3) for x in p]
    expect(
        np.allclose(got, want, atol=1e-9, rtol=0),
        "5.3",
        f"{p} W in dBm is {got}, not 10 log10(P / 1 mW) = {want}",
    )
