"""Properties of the ``wifi_ekf`` capability: RSSI links fused directly in the EKF.

Not in the thesis (issue 14). Each property is checked against something computed here:
eq 5.4 written out with ``math`` at a receiver placed with scipy's rotations (eq 5.21
corrected), central differences of the implementation's own ``h`` (its Jacobian), the
textbook EKF correction in numpy on the implementation's own ``h`` and ``H``, and two
invariances: a common shift of every reading is what ``b`` absorbs, and a link that drops
out removes its row and nothing else.

States are the 15 entries of eq 6.10 (world ENU position, roll-pitch-yaw with
``R = Rz(yaw) Ry(pitch) Rx(roll)``, body rates) or 16 with the shared shadowing ``b`` [dB]
last; RSSI in dBm, SI units.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance.invoke import call_ok
from agvloc.conformance.marks import expect, property_case

CAP = "wifi_ekf"
C = 299_792_458.0
RADIO = {"frequency": 2442e6, "tx_power_dbm": 50.0, "tx_gain_dbi": 2.5, "rx_gain_dbi": 2.5}
seeds = st.integers(0, 2**32 - 1)


def _scene(seed: int, n: int) -> dict:
    """Six transmitters 5 m up around a vehicle with a random attitude and offset."""
    rng = np.random.default_rng(seed)
    tx = np.column_stack([rng.uniform(-80, 80, 6), rng.uniform(-80, 80, 6), np.full(6, 5.0)])
    x = np.zeros(n)
    x[0:3] = [rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(0, 1)]
    x[3:5] = rng.uniform(-0.3, 0.3, 2)
    x[5] = rng.uniform(-math.pi, math.pi)
    x[6:15] = rng.normal(0, 0.5, 9)
    if n == 16:
        x[15] = rng.normal(0, 6)
    t = rng.uniform(-2, 2, 3)
    return {
        "x": x,
        "transmitters": tx,
        **RADIO,
        "exponent": float(rng.uniform(2, 5)),
        "t_r_v": t,
        "links": list(range(6)),
    }


def _eq54(args: dict) -> np.ndarray:
    x = np.asarray(args["x"], float)
    p_r = x[0:3] + Rotation.from_euler("xyz", x[3:6]).apply(args["t_r_v"])
    lam = C / args["frequency"]
    p0 = (
        args["tx_power_dbm"]
        + args["tx_gain_dbi"]
        + args["rx_gain_dbi"]
        + 20 * math.log10(lam)
        - 20 * math.log10(4 * math.pi)
    )
    b = x[15] if x.shape[0] == 16 else 0.0
    out = []
    for i in args["links"]:
        d = math.dist(p_r, args["transmitters"][i])
        out.append(p0 - 10 * args["exponent"] * math.log10(d) - b)
    return np.asarray(out)


@property_case(CAP, "5.4", "h_is_eq_5_4_at_the_receiver")
@given(seed=seeds, n=st.sampled_from([15, 16]))
def test_h_is_eq_54(impl, seed, n):
    args = _scene(seed, n)
    args["t_r_v"] = np.zeros(3)  # the offset is the next property's
    got = np.asarray(call_ok(impl, "rssi_measurement", args)["rssi_dbm"], float)
    want = _eq54(args)
    expect(
        np.allclose(got, want, atol=1e-9),
        "5.4",
        f"h {got.tolist()} is not eq 5.4 written out {want.tolist()}",
    )


@property_case(CAP, "5.21", "receiver_offset_turns_with_the_vehicle")
@given(seed=seeds)
def test_offset_turns(impl, seed):
    args = _scene(seed, 15)
    got = np.asarray(call_ok(impl, "rssi_measurement", args)["rssi_dbm"], float)
    want = _eq54(args)
    expect(
        np.allclose(got, want, atol=1e-9),
        "5.21",
        f"with the offset {np.round(args['t_r_v'], 3).tolist()} at yaw "
        f"{args['x'][5]:.3f} h is {got.tolist()}, not {want.tolist()} "
        "(p_r = p + R_v^w t_r_v)",
    )


@property_case(CAP, "5.4, B.2", "a_common_shift_is_what_b_absorbs")
@given(seed=seeds, shift=st.floats(-20.0, 20.0))
def test_bias_shift(impl, seed, shift):
    args = _scene(seed, 16)
    h0 = np.asarray(call_ok(impl, "rssi_measurement", args)["rssi_dbm"], float)
    x = np.array(args["x"], float)
    x[15] += shift
    h1 = np.asarray(call_ok(impl, "rssi_measurement", {**args, "x": x})["rssi_dbm"], float)
    expect(
        np.allclose(h1, h0 - shift, atol=1e-9),
        "5.4, B.2",
        f"raising b by {shift} dB must lower every link by as much (RSSI = ... - x)",
    )
    H = np.asarray(call_ok(impl, "rssi_measurement_jacobian", args)["H"], float)
    expect(
        np.allclose(H[:, 15], -1.0, atol=1e-9),
        "5.4, B.2",
        f"dh/db is {H[:, 15].tolist()}, not -1 for every link",
    )


@property_case(CAP, "6.3, 5.4", "jacobian_matches_finite_differences")
@given(seed=seeds, n=st.sampled_from([15, 16]))
def test_jacobian_finite_differences(impl, seed, n):
    args = _scene(seed, n)
    H = np.asarray(call_ok(impl, "rssi_measurement_jacobian", args)["H"], float)
    x = np.asarray(args["x"], float)
    eps = 1e-5
    fd = np.zeros((len(args["links"]), n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        a = call_ok(impl, "rssi_measurement", {**args, "x": x + e})["rssi_dbm"]
        b = call_ok(impl, "rssi_measurement", {**args, "x": x - e})["rssi_dbm"]
        fd[:, j] = (np.asarray(a, float) - np.asarray(b, float)) / (2 * eps)
    worst = np.unravel_index(int(np.argmax(np.abs(H - fd))), H.shape)
    expect(
        H.shape == fd.shape and np.allclose(H, fd, atol=1e-6),
        "6.3, 5.4",
        f"H{list(worst)} = {H[worst]:.9g}, finite differences of h give {fd[worst]:.9g}",
    )


def _update_args(seed: int, n: int) -> dict:
    args = _scene(seed, n)
    rng = np.random.default_rng(seed + 1)
    z = _eq54(args) + rng.normal(0, 3.0, 6)
    A = rng.normal(0, 1, (n, n))
    P = A @ A.T / n + 0.1 * np.eye(n)
    P[0:3, 0:3] += 4 * np.eye(3)
    del args["links"]
    return {
        **args,
        "P": 0.5 * (P + P.T),
        "rssi_dbm": z,
        "cutoff_dbm": -200.0,
        "link_sigma_db": 3.0,
        "shadowing": "common_mode" if n == 16 else "per_link",
        "gate": None,
    }


@property_case(CAP, "6.7-6.9, 5.4", "update_is_the_textbook_ekf_on_h_and_H")
@given(seed=seeds, n=st.sampled_from([15, 16]))
def test_update_textbook(impl, seed, n):
    args = _update_args(seed, n)
    out = call_ok(impl, "wifi_ekf_update", args)
    geo = {k: args[k] for k in ("x", "transmitters", *RADIO, "exponent", "t_r_v")}
    geo["links"] = list(range(6))
    h = np.asarray(call_ok(impl, "rssi_measurement", geo)["rssi_dbm"], float)
    H = np.asarray(call_ok(impl, "rssi_measurement_jacobian", geo)["H"], float)
    P, R = np.asarray(args["P"]), 9.0 * np.eye(6)
    nu = args["rssi_dbm"] - h
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    x = args["x"] + K @ nu
    x[3:6] = np.angle(np.exp(1j * x[3:6]))
    A = np.eye(n) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    gx, gP = np.asarray(out["x"], float), np.asarray(out["P"], float)
    dx = gx - x
    dx[3:6] = np.angle(np.exp(1j * dx[3:6]))
    expect(
        np.allclose(dx, 0.0, atol=1e-7 * max(1.0, float(np.max(np.abs(x))))),
        "6.7-6.9, 5.4",
        f"x is not x + L (z - h(x)) with its own h and H (worst {np.max(np.abs(dx)):.3g})",
    )
    expect(
        np.allclose(gP, Pn, atol=1e-8 * float(np.max(np.abs(Pn)))),
        "6.7-6.9, 5.4",
        "P is not (I - L H) P (I - L H)^T + L R L^T with its own H",
    )
    expect(
        math.isclose(float(out["nis"]), float(nu @ np.linalg.solve(S, nu)), rel_tol=1e-7),
        "6.7-6.9, 5.4",
        "nis is not nu^T S^-1 nu",
    )


@property_case(CAP, "5.2.1", "a_dropped_link_removes_its_row_only")
@given(
    seed=seeds,
    n=st.sampled_from([15, 16]),
    drop=st.integers(0, 4),
    how=st.sampled_from(["nan", "below"]),
)
def test_dropout_keeps_rows(impl, seed, n, drop, how):
    args = _update_args(seed, n)
    args["cutoff_dbm"] = float(np.min(args["rssi_dbm"])) - 10.0
    full = call_ok(impl, "wifi_ekf_update", args)
    z = np.array(args["rssi_dbm"], float)
    z[drop] = math.nan if how == "nan" else args["cutoff_dbm"] - 1.0
    part = call_ok(impl, "wifi_ekf_update", {**args, "rssi_dbm": z})
    keep = [i for i in range(6) if i != drop]
    expect(
        list(part["links"]) == keep,
        "5.2.1",
        f"links {list(part['links'])} after dropping {drop} ({how}), expected {keep}",
    )
    fi = np.asarray(full["innovation"], float)[keep]
    pi = np.asarray(part["innovation"], float)
    fS = np.asarray(full["S"], float)[np.ix_(keep, keep)]
    expect(
        pi.shape == fi.shape
        and np.allclose(pi, fi, atol=1e-9)
        and np.allclose(np.asarray(part["S"], float), fS, atol=1e-9 * np.max(np.abs(fS))),
        "5.2.1",
        f"dropping link {drop} changed the other links' innovations or S: rows "
        "moved onto another transmitter",
    )
