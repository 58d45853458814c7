"""Vectors of the ``wifi_ekf`` capability: RSSI links fused directly in the EKF.

Not in the thesis (issue 14; :mod:`agvloc.reference.wifi_ekf`). Expected values come
from the reference adapter, checked against an oracle (:mod:`.oracles`) that shares
no code with it: ``h`` is :func:`agvloc.reference.rssi.received_power_dbm` (eq 5.4) at distances
from scipy's rotations (the receiver offset turned by the attitude, eq 5.21 corrected);
``H`` is the central difference of that oracle; the update is a dense textbook EKF (numpy
inverse, simple Joseph form) on the oracle's ``h`` and ``H`` with the usable links picked
by an explicit loop. The layouts are Table A.4 (``moving``) and Table A.2
(``stationary_8``) from ``agvloc.fixtures.thesis``; the radio is Table 7.5.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from agvloc.conformance.vectors import VectorFile, oracles
from agvloc.fixtures import thesis
from agvloc.reference import rssi

FLAGS = {
    "thesis_layout": "a transmitter layout of Appendix A (Tables A.2, A.4) and the Table 7.5 radio",
    "rotated_offset": "a receiver offset with the vehicle turned: catches eq 5.21 as printed "
    "(offset not rotated)",
    "common_mode": "the 16-state filter with Listing B.2's shared shadowing b (not in the "
    "thesis): catches a sign error on b",
    "link_dropout": "links missing (NaN) or below the cut-off: catches rows moved onto "
    "another transmitter",
    "cutoff_equality": "a reading exactly at the cut-off (not used: RSSI > cutoff)",
    "natural_log": "distances far from 10 m, where ln for log10 shows",
    "outlier_gate": "an outlier reading rejected by the NIS gate",
    "no_link": "no reading above the cut-off: nothing fused",
    "exponent": "path loss exponents other than 3",
    "random": "random valid input (seeded)",
    "invalid_shape": "argument of the wrong shape",
    "non_finite": "NaN or infinity in an argument",
    "non_positive": "a frequency, exponent or std <= 0",
    "bad_value": "an argument outside its domain",
    "degenerate": "a receiver on a transmitter (log10(0))",
}

RNG_SEED = 514  # eq 5.4, chapter 14 of the issues
EXPONENT = 3.0  # not printed in the thesis (errata R3)
T_R_V = [0.8, -0.3, 2.1]  # not printed in the thesis (errata T3)
CUTOFF = -85.0


def _radio() -> dict[str, float]:
    spec = thesis.radio_spec()
    return {
        "frequency": spec.frequency_hz,
        "tx_power_dbm": spec.tx_power_dbm,
        "tx_gain_dbi": spec.tx_gain_db,
        "rx_gain_dbi": spec.rx_gain_db,
    }


def _layout(name: str) -> np.ndarray:
    return np.asarray(thesis.transmitter_layouts()[name].positions, dtype=float)


def _agree(got: Any, want: Any, atol: float, what: str) -> None:
    g, w = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(w)))) if w.size else 1.0
    if g.shape != w.shape or not np.allclose(g, w, atol=atol * scale, rtol=0):
        raise AssertionError(f"reference disagrees with the oracle on {what}: {got} vs {want}")


# -------------------------------------------------------------------- cases


def _state(
    pos: tuple[float, float, float],
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    b: float | None = None,
) -> np.ndarray:
    x = np.zeros(15 if b is None else 16)
    x[0:3], x[3:6] = pos, rpy
    x[6] = 1.4
    if b is not None:
        x[15] = b
    return x


def _geometry_cases(rng: np.random.Generator) -> list[tuple[str, str, dict[str, Any], list[str]]]:
    """(group equation, comment, args, flags) shared by h and H."""
    moving, st8 = _layout("moving"), _layout("stationary_8")
    base = {"transmitters": moving, **_radio(), "exponent": EXPONENT, "t_r_v": [0.0, 0.0, 0.0]}
    out: list[tuple[str, str, dict[str, Any], list[str]]] = [
        (
            "5.4",
            "Table A.4 layout, vehicle at (-20, -40), receiver at the origin",
            {**base, "x": _state((-20.0, -40.0, 0.35)), "links": list(range(14))},
            ["thesis_layout", "natural_log"],
        ),
        (
            "5.4",
            "Table A.2 layout, exponent 2 (free space)",
            {
                **base,
                "transmitters": st8,
                "exponent": 2.0,
                "x": _state((-36.0, -81.0, 0.35)),
                "links": list(range(len(st8))),
            },
            ["thesis_layout", "exponent", "natural_log"],
        ),
        (
            "5.4",
            "exponent 4.5, a few links in any order",
            {**base, "exponent": 4.5, "x": _state((5.0, -20.0, 0.35)), "links": [13, 0, 6]},
            ["exponent", "natural_log"],
        ),
        (
            "5.4",
            "links 0, 2, 5 (1, 3, 4 dropped): rows stay on their transmitters",
            {**base, "x": _state((-30.0, -70.0, 0.35)), "links": [0, 2, 5]},
            ["link_dropout"],
        ),
        (
            "5.21",
            "offset (0.8, -0.3, 2.1) m, vehicle turned a quarter left",
            {
                **base,
                "t_r_v": T_R_V,
                "x": _state((-20.0, -40.0, 0.35), (0.0, 0.0, math.pi / 2)),
                "links": list(range(14)),
            },
            ["rotated_offset", "thesis_layout"],
        ),
        (
            "5.21",
            "offset 3 m forward, vehicle facing west (half turn)",
            {
                **base,
                "t_r_v": [3.0, 0.0, 1.0],
                "x": _state((-36.0, -60.0, 0.35), (0.0, 0.0, math.pi)),
                "links": [2, 3, 4, 5],
            },
            ["rotated_offset"],
        ),
        (
            "5.4, B.2",
            "16-state: common-mode shadowing b = +4.2 dB weakens every link",
            {**base, "x": _state((-20.0, -40.0, 0.35), b=4.2), "links": list(range(14))},
            ["common_mode", "thesis_layout"],
        ),
        (
            "5.4, B.2",
            "16-state, b = -7 dB, offset and yaw",
            {
                **base,
                "t_r_v": T_R_V,
                "x": _state((0.0, -30.0, 0.35), (0.0, 0.0, -2.0), b=-7.0),
                "links": [1, 4, 8, 11],
            },
            ["common_mode", "rotated_offset"],
        ),
    ]
    for k in range(3):
        x = _state(
            (rng.uniform(-50, 20), rng.uniform(-90, -10), rng.uniform(0, 1)),
            (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)),
            b=None if k == 0 else float(rng.normal(0, 6)),
        )
        links = sorted(int(i) for i in rng.choice(14, size=6, replace=False))
        eq = "5.4, B.2" if x.shape[0] == 16 else "5.21"
        flags = ["random", "rotated_offset"] + (["common_mode"] if x.shape[0] == 16 else [])
        out.append(
            (
                eq,
                f"random state {k} (roll, pitch, yaw, offset), 6 links",
                {**base, "t_r_v": T_R_V, "x": x, "links": links},
                flags,
            )
        )
    return out


def _invalid_geometry() -> list[tuple[str, dict[str, Any], list[str], str, str]]:
    moving = _layout("moving")
    base = {
        "transmitters": moving,
        **_radio(),
        "exponent": EXPONENT,
        "t_r_v": T_R_V,
        "x": _state((-20.0, -40.0, 0.35)),
        "links": [0, 1, 2],
    }
    on_tx = _state(tuple(moving[3] - np.array(T_R_V)))
    return [
        (
            "a 14-entry state",
            {**base, "x": np.zeros(14)},
            ["invalid_shape"],
            "invalid_argument",
            "x",
        ),
        (
            "transmitters of 2 coordinates",
            {**base, "transmitters": moving[:, :2]},
            ["invalid_shape"],
            "invalid_argument",
            "transmitters",
        ),
        (
            "a link index past the last transmitter",
            {**base, "links": [0, 14]},
            ["bad_value"],
            "invalid_argument",
            "links",
        ),
        ("a repeated link", {**base, "links": [2, 2]}, ["bad_value"], "invalid_argument", "links"),
        ("exponent 0", {**base, "exponent": 0.0}, ["non_positive"], "invalid_argument", "exponent"),
        (
            "frequency 0",
            {**base, "frequency": 0.0},
            ["non_positive"],
            "invalid_argument",
            "frequency",
        ),
        (
            "NaN in the receiver offset",
            {**base, "t_r_v": [math.nan, 0.0, 0.0]},
            ["non_finite"],
            "invalid_argument",
            "t_r_v",
        ),
        (
            "receiver on transmitter 3",
            {**base, "x": on_tx, "links": [3]},
            ["degenerate"],
            "degenerate_geometry",
            "x",
        ),
    ]


def _measurement(v: VectorFile, rng: np.random.Generator) -> None:
    cases = _geometry_cases(rng)
    for op, what, key, tol in [
        ("rssi_measurement", "h_j = P0 - 10 a log10 |p + R t_r_v - B_i| - b", "rssi_dbm", 1e-9),
        ("rssi_measurement_jacobian", "H = dh/dx, exact", "H", 1e-9),
    ]:
        groups = {}
        for eq in ("5.4", "5.21", "5.4, B.2"):
            label = eq if op == "rssi_measurement" or eq != "5.4" else "6.3, 5.4"
            oracle = (
                "agvloc.reference.rssi.received_power_dbm at distances from scipy Rotation"
                if op == "rssi_measurement"
                else "central differences (step 1e-6) of that oracle"
            )
            groups[eq] = v.group(op, what, oracle, atol=tol, rtol=1e-9, equation=label)
        for eq, comment, args, flags in cases:
            x = np.asarray(args["x"], float)
            got = groups[eq].expect(comment, args, flags=flags)[key]
            if op == "rssi_measurement":
                _agree(got, oracles.rssi_links(args, x), 1e-11, comment)
            else:
                _agree(got, oracles.rssi_links_jacobian(args, x), 1e-7, comment)
        for comment, args, flags, kind, name in _invalid_geometry():
            groups["5.4"].reject(comment, args, flags=flags, argument=name, kind=kind)


def _readings(x: np.ndarray, tx: np.ndarray, shade: np.ndarray) -> np.ndarray:
    p_r = x[0:3] + Rotation.from_euler("xyz", x[3:6]).apply(T_R_V)
    d = np.linalg.norm(p_r - tx, axis=1)
    spec = thesis.radio_spec()
    radio = rssi.RadioSpec(spec.frequency_hz, spec.tx_power_dbm, spec.tx_gain_db, spec.rx_gain_db)
    return np.asarray(rssi.received_power_dbm(d, radio, EXPONENT, shade))


def _update(v: VectorFile, rng: np.random.Generator) -> None:
    moving = _layout("moving")
    truth = _state((-20.0, -40.0, 0.35), (0.0, 0.0, 0.6))
    P15 = np.diag([4.0, 4.0, 0.01, 1e-4, 1e-4, 0.04] + [0.1] * 9)
    P16 = np.zeros((16, 16))
    P16[:15, :15], P16[15, 15] = P15, 36.0
    prior = truth + np.r_[1.5, -1.2, 0.0, 0.0, 0.0, 0.1, np.zeros(9)]
    prior16 = np.r_[prior, 0.0]
    base = {
        "transmitters": moving,
        **_radio(),
        "exponent": EXPONENT,
        "t_r_v": T_R_V,
        "cutoff_dbm": CUTOFF,
        "gate": None,
    }
    per_link = _readings(truth, moving, rng.normal(0, 6.0, 14))
    shared = _readings(
        truth, moving, rssi.draw_shadowing(14, 6.0, rng, "per_epoch") + rng.normal(0, 1.0, 14)
    )
    dropped = shared.copy()
    dropped[2] = math.nan  # not heard
    dropped[5] = CUTOFF - 3.0  # below the cut-off
    dropped[9] = CUTOFF  # exactly at it: not used
    outlier = per_link.copy()
    outlier[6] += 45.0
    groups = {
        eq: v.group(
            "wifi_ekf_update",
            "EKF correction with the usable links' RSSI",
            "dense textbook EKF (numpy inverse) on the scipy/reference.rssi "
            "oracle h and its central-difference H",
            atol=1e-7,
            rtol=1e-7,
            equation=eq,
        )
        for eq in ("6.7-6.9, 5.4", "5.4, B.2", "5.2.1")
    }
    pl = {**base, "x": prior, "P": P15, "link_sigma_db": 6.0, "shadowing": "per_link"}
    cm = {**base, "x": prior16, "P": P16, "link_sigma_db": 1.0, "shadowing": "common_mode"}
    cases: list[tuple[str, str, dict[str, Any], list[str]]] = [
        (
            "6.7-6.9, 5.4",
            "per-link shadowing 6 dB, Table A.4 layout, receiver offset, yaw 0.6",
            {**pl, "rssi_dbm": per_link},
            ["thesis_layout", "rotated_offset"],
        ),
        (
            "6.7-6.9, 5.4",
            "the same with a gate at 5 (accepted)",
            {**pl, "rssi_dbm": per_link, "gate": 5.0},
            ["thesis_layout"],
        ),
        (
            "6.7-6.9, 5.4",
            "a reflection 45 dB too strong on link 6: rejected by the gate",
            {**pl, "rssi_dbm": outlier, "gate": math.sqrt(40.0)},
            ["outlier_gate"],
        ),
        (
            "5.4, B.2",
            "16-state, Listing B.2's shared draw plus 1 dB per link",
            {**cm, "rssi_dbm": shared},
            ["common_mode", "thesis_layout"],
        ),
        (
            "5.4, B.2",
            "16-state, a prior on b of 3 dB already",
            {**cm, "x": np.r_[prior, 3.0], "rssi_dbm": shared},
            ["common_mode"],
        ),
        (
            "5.2.1",
            "16-state, link 2 not heard, 5 below and 9 at the cut-off",
            {**cm, "rssi_dbm": dropped},
            ["link_dropout", "cutoff_equality", "common_mode"],
        ),
        (
            "5.2.1",
            "per-link, the same three links missing",
            {**pl, "rssi_dbm": dropped},
            ["link_dropout", "cutoff_equality"],
        ),
        (
            "5.2.1",
            "per-link, only the last two links heard",
            {**pl, "rssi_dbm": np.r_[np.full(12, math.nan), per_link[12:]]},
            ["link_dropout"],
        ),
        (
            "5.2.1",
            "nothing above the cut-off: nothing fused",
            {**pl, "rssi_dbm": np.full(14, -90.0)},
            ["no_link"],
        ),
    ]
    for eq, comment, args, flags in cases:
        got = groups[eq].expect(comment, args, flags=flags)
        want = oracles.wifi_ekf_update(args)
        for key, value in want.items():
            if key == "accepted" or key == "links":
                if value != got[key]:
                    raise AssertionError(f"{comment}: {key} {got[key]} vs the oracle's {value}")
            else:
                _agree(got[key], value, 1e-6, f"{comment}: {key}")
    g = groups["6.7-6.9, 5.4"]
    for comment, change, flags, name in [
        (
            "shadowing 'per_epoch' (not a form of this filter)",
            {"shadowing": "per_epoch"},
            ["bad_value"],
            "shadowing",
        ),
        (
            "a 16-entry state with per-link shadowing",
            {"x": prior16, "P": P16},
            ["invalid_shape"],
            "x",
        ),
        ("link_sigma_db 0", {"link_sigma_db": 0.0}, ["non_positive"], "link_sigma_db"),
        (
            "13 readings for 14 transmitters",
            {"rssi_dbm": per_link[:13]},
            ["invalid_shape"],
            "rssi_dbm",
        ),
        (
            "an infinite reading",
            {"rssi_dbm": np.r_[per_link[:13], math.inf]},
            ["non_finite"],
            "rssi_dbm",
        ),
        ("a covariance that is not positive semi-definite", {"P": -P15}, ["bad_value"], "P"),
        ("a negative gate", {"gate": -1.0}, ["non_positive"], "gate"),
        ("a NaN cut-off", {"cutoff_dbm": math.nan}, ["non_finite"], "cutoff_dbm"),
    ]:
        g.reject(comment, {**pl, "rssi_dbm": per_link, **change}, flags=flags, argument=name)


def generate() -> VectorFile:
    v = VectorFile(
        family="wifi",
        capability="wifi_ekf",
        flags=FLAGS,
        header=[
            "RSSI links fused directly in the EKF (issue 14; not in the thesis): eq 5.4 as "
            "the measurement function of the 15-state filter of eq 6.10, and of a 16-state "
            "filter with Listing B.2's shared shadowing as a state.",
            "Receiver offset turned with the vehicle (eq 5.21 corrected); links above the "
            "cut-off only, rows in increasing transmitter order (thesis 5.2.1).",
            f"Path loss exponent {EXPONENT} and offset {T_R_V} m are not printed in the "
            "thesis (errata R3, T3); the layouts are Tables A.2 and A.4, the radio Table 7.5.",
        ],
    )
    rng = np.random.default_rng(RNG_SEED)
    _measurement(v, rng)
    _update(v, rng)
    return v
