"""Vectors of the ``rssi`` capability (thesis 5.1, eqs 5.1-5.5).

Expected values come from the reference adapter of :mod:`agvloc.reference.rssi`, checked
against independent sources: the published values of the ns-3 network
simulator's own propagation-loss tests (Friis at 100-2000 m, log-distance with
exponent 3 at 10-80 m), the thesis's Table 7.5 (50 dBm = 100 W), the thesis's
Listing B.2 formulas re-typed with ``math``, and closed forms written out here.
The thesis radio (Table 7.5) comes from ``agvloc.fixtures.thesis.radio_spec()``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.vectors import VectorFile, oracles
from agvloc.fixtures import thesis
from agvloc.reference import rssi

FLAGS = {
    "ns3": "published values of ns-3's propagation-loss-model test suite",
    "thesis_radio": "the Wi-Fi radio of Table 7.5 (2442 MHz, 2.5 dBi, 50 dBm)",
    "listing_b2": "agrees with Listing B.2's own RSSI / distance formulas",
    "dbw_for_dbm": "catches eq 5.3 as printed (10 log10 P(W) is dBW, not dBm)",
    "db_linear_mixup": "catches dBi gains used as linear factors or linear gains as dB",
    "natural_log": "catches ln in place of log10",
    "sign_flip": "catches a sign flip in the exponent of eq 5.5",
    "exponent": "path loss exponents other than 2 (eq 5.2)",
    "shadowing": "a non-zero shadowing draw in eq 5.4 (x enters with a minus sign)",
    "cutoff_equality": "a reading exactly at the cut-off (not usable: RSSI > cutoff)",
    "thesis_cutoff": "the chapter 5.2 / 8 cut-offs (-85, -80, -75 dBm)",
    "above_reference": "an RSSI above the 1 m power (would give d < 1 m)",
    "non_positive": "a frequency, distance, power, gain or exponent <= 0",
    "non_finite": "NaN or infinity in an argument",
    "invalid_shape": "argument of the wrong shape",
    "random": "random valid input (seeded)",
}

RNG_SEED = 51  # section 5.1
C = oracles.SPEED_OF_LIGHT

# ns-3 src/propagation/test/propagation-loss-model-test-suite.cc
NS3_LAMBDA = 0.125
NS3_PT_W = 0.05035702
NS3_FRIIS = [
    (100.0, 4.98265e-10),
    (500.0, 1.99306e-11),
    (1000.0, 4.98265e-12),
    (2000.0, 1.24566e-12),
]
NS3_LOGDIST = [(10.0, 4.98265e-9), (20.0, 6.22831e-10), (40.0, 7.78539e-11), (80.0, 9.73173e-12)]


def _merge(base: dict[str, Any], extra: Any) -> dict[str, Any]:
    return {**base, **extra}


def _check(got: Any, want: np.ndarray, rtol: float, what: str) -> None:
    if not np.allclose(np.asarray(got, dtype=float), want, rtol=rtol, atol=0.0):
        raise AssertionError(f"reference disagrees with the oracle on {what}: {got} vs {want}")


def _thesis() -> dict[str, float]:
    spec = thesis.radio_spec()
    return {
        "frequency": spec.frequency_hz,
        "tx_power_dbm": spec.tx_power_dbm,
        "tx_gain_dbi": spec.tx_gain_db,
        "rx_gain_dbi": spec.rx_gain_db,
    }


def _conversions(v: VectorFile) -> None:
    g = v.group(
        "wavelength",
        "lambda = c / f",
        "closed form c / f with c = 299792458 m/s",
        atol=0.0,
        rtol=1e-12,
    )
    for comment, f, flags in [
        ("2442 MHz (Table 7.5)", 2442e6, ["thesis_radio"]),
        ("ns-3's 0.125 m", C / NS3_LAMBDA, ["ns3"]),
        ("5 GHz", 5e9, []),
    ]:
        got = g.expect(comment, {"frequency": f}, flags=flags)["wavelength"]
        _check(got, np.array(C / f), 1e-15, comment)
    for comment, f, flag in [
        ("zero", 0.0, "non_positive"),
        ("negative", -2.4e9, "non_positive"),
        ("NaN", math.nan, "non_finite"),
    ]:
        g.reject(
            f"{comment} frequency",
            {"frequency": f},
            flags=[flag],
            argument="frequency",
        )

    g = v.group(
        "watts_to_dbm",
        "P_dBm = 10 log10(P / 1 mW)",
        "Table 7.5 (100 W = 50 dBm) and the definition of the milliwatt",
        atol=1e-12,
    )
    powers = [100.0, 1e-3, 1.0, NS3_PT_W]
    got = g.expect(
        "100 W (Table 7.5), 1 mW, 1 W, ns-3's 0.05035702 W",
        {"power": powers},
        flags=["thesis_radio", "dbw_for_dbm", "ns3"],
    )["power_dbm"]
    _check(got[:3], np.array([50.0, 0.0, 30.0]), 1e-15, "Table 7.5")
    g.reject(
        "zero power",
        {"power": [1.0, 0.0]},
        flags=["non_positive"],
        argument="power",
    )
    g.reject(
        "NaN power",
        {"power": [math.nan]},
        flags=["non_finite"],
        argument="power",
    )
    g = v.group(
        "dbm_to_watts",
        "P = 1 mW 10^(P_dBm / 10)",
        "Table 7.5 (50 dBm = 100 W)",
        atol=0.0,
        rtol=1e-12,
    )
    got = g.expect(
        "50 dBm (Table 7.5), 0 dBm, -85 dBm (the cut-off)",
        {"power_dbm": [50.0, 0.0, -85.0]},
        flags=["thesis_radio", "dbw_for_dbm"],
    )["power"]
    _check(got, np.array([100.0, 1e-3, 10 ** (-8.5) * 1e-3]), 1e-12, "dbm_to_watts")
    g.reject(
        "infinite dBm",
        {"power_dbm": [math.inf]},
        flags=["non_finite"],
        argument="power_dbm",
    )
    g = v.group("gain_to_dbi", "G_dBi = 10 log10 G", "closed form", atol=1e-12)
    gains = [1.0, 10.0, 10**0.25, 2.5]
    got = g.expect(
        "1, 10, 10^0.25 (2.5 dBi, Table 7.5) and 2.5 (not 2.5 dBi)",
        {"gain": gains},
        flags=["db_linear_mixup", "thesis_radio"],
    )["gain_dbi"]
    _check(got[:3], np.array([0.0, 10.0, 2.5]), 1e-12, "gain_to_dbi")
    g.reject(
        "negative gain",
        {"gain": [-1.0]},
        flags=["non_positive"],
        argument="gain",
    )
    g = v.group("dbi_to_gain", "G = 10^(G_dBi / 10)", "closed form", atol=0.0, rtol=1e-12)
    got = g.expect(
        "0, 2.5 (Table 7.5) and -3 dBi",
        {"gain_dbi": [0.0, 2.5, -3.0]},
        flags=["db_linear_mixup", "thesis_radio"],
    )["gain"]
    _check(got, np.array([1.0, 10**0.25, 10**-0.3]), 1e-12, "dbi_to_gain")
    g.reject(
        "a NaN gain",
        {"gain_dbi": [2.5, math.nan]},
        flags=["non_finite"],
        argument="gain_dbi",
    )


def _friis(v: VectorFile) -> None:
    f_ns3 = C / NS3_LAMBDA
    g = v.group(
        "friis_ratio",
        "Pr/Pt = Gt Gr (lambda / (4 pi d))^2",
        "ns-3 propagation-loss-model-test-suite.cc (FriisPropagationLossModel)",
        atol=0.0,
        rtol=5e-6,
    )
    d = [x for x, _ in NS3_FRIIS]
    got = g.expect(
        "ns-3: lambda 0.125 m, unit gains, 100-2000 m",
        {"distance": d, "frequency": f_ns3, "gain_tx": 1.0, "gain_rx": 1.0},
        flags=["ns3", "natural_log"],
    )["ratio"]
    _check(np.asarray(got) * NS3_PT_W, oracles.ns3_power(NS3_FRIIS), 5e-6, "ns-3 Friis")
    g2 = v.group(
        "friis_ratio", "Pr/Pt = Gt Gr (lambda / (4 pi d))^2", "closed form", atol=0.0, rtol=1e-12
    )
    gt = gr = 10**0.25
    d2 = [1.0, 13.0, 250.0]
    got = g2.expect(
        "thesis radio, linear gains 10^0.25 (2.5 dBi)",
        {"distance": d2, "frequency": 2442e6, "gain_tx": gt, "gain_rx": gr},
        flags=["thesis_radio", "db_linear_mixup"],
    )["ratio"]
    _check(got, oracles.friis_ratio(np.array(d2), 2442e6, gt, gr), 1e-12, "Friis closed form")
    for comment, args, flag, name in [
        ("zero distance", {"distance": [1.0, 0.0]}, "non_positive", "distance"),
        ("zero frequency", {"frequency": 0.0}, "non_positive", "frequency"),
        ("zero gain", {"gain_rx": 0.0}, "non_positive", "gain_rx"),
        ("distance matrix", {"distance": [[1.0, 2.0]]}, "invalid_shape", "distance"),
    ]:
        base = {"distance": [10.0], "frequency": 2442e6, "gain_tx": 1.0, "gain_rx": 1.0}
        g2.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )

    g = v.group(
        "log_distance_ratio",
        "Pr/Pt = Gt Gr / d^a (lambda / (4 pi))^2",
        "ns-3 propagation-loss-model-test-suite.cc (LogDistancePropagationLossModel, "
        "reference loss 40.045997 dB at 1 m, exponent 3)",
        atol=0.0,
        rtol=5e-6,
    )
    d = [x for x, _ in NS3_LOGDIST]
    got = g.expect(
        "ns-3: exponent 3, 10-80 m",
        {"distance": d, "frequency": f_ns3, "exponent": 3.0, "gain_tx": 1.0, "gain_rx": 1.0},
        flags=["ns3", "exponent", "natural_log"],
    )["ratio"]
    want = oracles.ns3_power(NS3_LOGDIST)
    _check(np.asarray(got) * NS3_PT_W, want, 5e-6, "ns-3 log-distance")
    g.reject(
        "zero exponent",
        {"distance": d, "frequency": f_ns3, "exponent": 0.0, "gain_tx": 1.0, "gain_rx": 1.0},
        flags=["non_positive"],
        argument="exponent",
    )


def _rssi(v: VectorFile, rng: np.random.Generator) -> None:
    radio = _thesis()
    f, pt, gt, gr = (radio[k] for k in ("frequency", "tx_power_dbm", "tx_gain_dbi", "rx_gain_dbi"))
    spec = rssi.RadioSpec(**radio)
    g = v.group(
        "received_power",
        "eq 5.4 in dBm with shadowing x",
        "Listing B.2 lines 58-59 re-typed with math.log10",
        atol=1e-9,
    )
    g_ns3 = v.group(
        "received_power",
        "eq 5.4 in dBm",
        "ns-3 log-distance published values (Pt 17.0206 dBm, 0 dBi, exponent 3)",
        atol=0.0,
        rtol=5e-6,
    )
    d = [x for x, _ in NS3_LOGDIST]
    ns3_radio = {
        "frequency": C / NS3_LAMBDA,
        "tx_power_dbm": 10 * math.log10(NS3_PT_W) + 30,
        "tx_gain_dbi": 0.0,
        "rx_gain_dbi": 0.0,
    }
    # The expected value is ns-3's published one in dBm (the reference agrees to 5e-6).
    g_ns3.expect(
        "ns-3 log-distance as dBm (10 log10 of 4.98265e-9 W + 30 ...)",
        {"distance": d, **ns3_radio, "exponent": 3.0, "shadowing_db": [0.0] * 4},
        flags=["ns3", "natural_log", "dbw_for_dbm"],
        result={"rssi_dbm": oracles.watts_to_dbm(oracles.ns3_power(NS3_LOGDIST))},
    )
    for a in (2.0, 3.0, 4.5, 6.0):
        dist = [2.0, 13.7, 60.0, 250.0]
        x = [0.0, 1.7, -6.0, 12.0]
        got = g.expect(
            f"thesis radio, a = {a:g}, with shadowing",
            {"distance": dist, **radio, "exponent": a, "shadowing_db": x},
            flags=["thesis_radio", "listing_b2", "shadowing", "db_linear_mixup", "natural_log"]
            + (["exponent"] if a != 2 else []),
        )["rssi_dbm"]
        pairs = zip(dist, x, strict=True)
        want = np.array([oracles.listing_b2_rssi(di, xi, a, pt, gt, gr, f) for di, xi in pairs])
        _check(got, want, 1e-12, "Listing B.2 RSSI")
    for comment, args, flag, name in [
        ("zero distance", {"distance": [5.0, 0.0]}, "non_positive", "distance"),
        ("negative exponent", {"exponent": -2.0}, "non_positive", "exponent"),
        ("zero frequency", {"frequency": 0.0}, "non_positive", "frequency"),
        ("NaN distance", {"distance": [5.0, math.nan]}, "non_finite", "distance"),
        ("NaN Pt", {"tx_power_dbm": math.nan}, "non_finite", "tx_power_dbm"),
        (
            "3 shadowing draws for 2 links",
            {"shadowing_db": [0.0, 0.0, 0.0]},
            "invalid_shape",
            "shadowing_db",
        ),
    ]:
        base = {"distance": [5.0, 30.0], **radio, "exponent": 3.0, "shadowing_db": [0.0, 0.0]}
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )

    g = v.group(
        "distance_from_rssi",
        "eq 5.5: distance from RSSI",
        "Listing B.2 lines 22-23 re-typed with math.pow / math.log10",
        atol=0.0,
        rtol=1e-10,
    )
    p0 = spec.reference_power_dbm
    for a in (2.0, 3.5, 6.0):
        readings = [p0 - 0.5, 0.0, -40.0, -85.0, *rng.uniform(-90.0, -20.0, 3).tolist()]
        got = g.expect(
            f"thesis radio, a = {a:g}: just below the 1 m power, 0, -40, -85 dBm and random",
            {"rssi_dbm": readings, **radio, "exponent": a},
            flags=["thesis_radio", "listing_b2", "natural_log", "sign_flip", "random"]
            + (["exponent"] if a != 2 else []),
        )["distance"]
        want = np.array([oracles.listing_b2_distance(r, a, pt, gt, gr, f) for r in readings])
        _check(got, want, 1e-12, "Listing B.2 distance")
    base = {"rssi_dbm": [-60.0, -70.0], **radio, "exponent": 3.0}
    for comment, args, flag, name in [
        (
            "RSSI 2 dB above the 1 m power",
            {"rssi_dbm": [-60.0, p0 + 2.0]},
            "above_reference",
            "rssi_dbm",
        ),
        ("NaN RSSI", {"rssi_dbm": [-60.0, math.nan]}, "non_finite", "rssi_dbm"),
        ("infinite RSSI", {"rssi_dbm": [-math.inf]}, "non_finite", "rssi_dbm"),
        ("zero exponent", {"exponent": 0.0}, "non_positive", "exponent"),
        ("negative frequency", {"frequency": -1.0}, "non_positive", "frequency"),
        ("RSSI matrix", {"rssi_dbm": [[-60.0], [-70.0]]}, "invalid_shape", "rssi_dbm"),
    ]:
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )

    g = v.group(
        "usable_transmitters", "RSSI > cutoff", "Listing B.2 line 61 ('if r > -75')", atol=0.0
    )
    for cut in (-85.0, -80.0, -75.0):
        readings = [-70.0, cut, cut + 1e-9, cut - 1e-9, -90.0, -60.0]
        g.expect(
            f"cut-off {cut:g} dBm with a reading exactly at it",
            {"rssi_dbm": readings, "cutoff_dbm": cut},
            flags=["cutoff_equality", "thesis_cutoff"],
            result={"usable": oracles.listing_b2_usable(readings, cut)},
        )
    g.reject(
        "NaN reading",
        {"rssi_dbm": [-60.0, math.nan], "cutoff_dbm": -85.0},
        flags=["non_finite"],
        argument="rssi_dbm",
    )
    g.reject(
        "NaN cut-off",
        {"rssi_dbm": [-60.0], "cutoff_dbm": math.nan},
        flags=["non_finite"],
        argument="cutoff_dbm",
    )


def generate() -> VectorFile:
    v = VectorFile(
        family="rssi",
        capability="rssi",
        flags=FLAGS,
        header=[
            "RSSI model of thesis section 5.1: Friis (5.1), log-distance (5.2), dBm/dBi (5.3), "
            "RSSI with shadowing (5.4), distance from RSSI (5.5), the cut-off (5.2.1).",
            "Oracles: ns-3's propagation-loss test values, Table 7.5, Listing B.2's formulas.",
            "Units: Hz, m, W, dBm, dBi, dB. The reference distance of eq 5.2 is 1 m.",
        ],
    )
    rng = np.random.default_rng(RNG_SEED)
    _conversions(v)
    _friis(v)
    _rssi(v, rng)
    return v
