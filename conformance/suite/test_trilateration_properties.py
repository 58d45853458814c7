"""Properties of the ``trilateration`` capability (thesis 5.2, eqs 5.9-5.21, CRLB).

Independent checks computed here: the true position (noise-free ranges must
give it back), rigid motions of the whole layout (the fix moves with it), the
order of the non-reference beacons (it must not matter), the rank of random
coplanar layouts (numpy), scipy's Rotation for eq 5.21 and a finite-difference
Fisher information for the bound. Layouts and positions are drawn from seeded
numpy generators whose seed hypothesis chooses.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance.invoke import call_ok, invoke
from agvloc.conformance.marks import expect, property_case

CAP = "trilateration"
seeds = st.integers(0, 2**32 - 1)
references = st.sampled_from(["first", "nearest", "mean"])


def _layout(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random 3D layout whose linear system is well conditioned (cond < 1e3)."""
    while True:
        b = rng.uniform(-50.0, 50.0, (n, 3))
        s = np.linalg.svd(b[1:] - b[0], compute_uv=False)
        if s[-1] > 1e-3 * s[0]:
            return b


def _ranges(b: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(b - x, axis=-1)


def _lls(impl, b, r, *, reference="first", known_height=None, usable=None, solver="normal"):
    return call_ok(
        impl,
        "trilaterate_lls",
        {
            "beacons": b,
            "ranges": r,
            "usable": usable,
            "reference": reference,
            "known_height": known_height,
            "solver": solver,
        },
    )


@property_case(CAP, "5.9-5.20", "exact_recovery_3d")
@given(
    seed=seeds,
    n=st.integers(4, 10),
    reference=references,
    solver=st.sampled_from(["normal", "pinv"]),
)
def test_exact_recovery_3d(impl, seed, n, reference, solver):
    rng = np.random.default_rng(seed)
    b = _layout(rng, n)
    x = rng.uniform(-40.0, 40.0, 3)
    got = np.asarray(_lls(impl, b, _ranges(b, x), reference=reference, solver=solver)["position"])
    expect(
        np.allclose(got, x, atol=1e-5),
        "5.9-5.20",
        f"{n} beacons, exact ranges, reference {reference}: fix {got.tolist()}, truth {x.tolist()}",
    )


@property_case(CAP, "5.9-5.20", "exact_recovery_known_height")
@given(seed=seeds, n=st.integers(3, 10), reference=references)
def test_exact_recovery_known_height(impl, seed, n, reference):
    rng = np.random.default_rng(seed)
    b = _layout(rng, n)
    b[:, 2] = 5.0  # coplanar like every thesis layout
    s = np.linalg.svd(b[1:, :2] - b[0, :2], compute_uv=False)
    if s[-1] < 1e-3 * s[0]:
        return  # nearly collinear in the plane: not this property's business
    x = np.array([*rng.uniform(-40.0, 40.0, 2), 0.35])
    got = np.asarray(
        _lls(impl, b, _ranges(b, x), reference=reference, known_height=0.35)["position"]
    )
    expect(
        np.allclose(got, x, atol=1e-5),
        "5.9-5.20",
        f"{n} coplanar beacons, known height: fix {got.tolist()}, truth {x.tolist()}",
    )


@property_case(CAP, "5.9-5.20", "order_of_non_reference_beacons")
@given(seed=seeds, n=st.integers(5, 10))
def test_order_invariance(impl, seed, n):
    rng = np.random.default_rng(seed)
    b = _layout(rng, n)
    r = _ranges(b, rng.uniform(-30.0, 30.0, 3)) * np.exp(rng.normal(0.0, 0.1, n))
    perm = np.concatenate([[0], 1 + rng.permutation(n - 1)])
    base = np.asarray(_lls(impl, b, r)["position"])
    moved = np.asarray(_lls(impl, b[perm], r[perm])["position"])
    expect(
        np.allclose(base, moved, atol=1e-6),
        "5.9-5.20",
        f"reordering the non-reference beacons moves the fix from {base.tolist()} "
        f"to {moved.tolist()}",
    )


@property_case(CAP, "5.9-5.20", "rigid_motion_equivariance")
@given(seed=seeds, reference=references)
def test_rigid_motion(impl, seed, reference):
    rng = np.random.default_rng(seed)
    b = _layout(rng, 8)
    r = _ranges(b, rng.uniform(-30.0, 30.0, 3)) * np.exp(rng.normal(0.0, 0.1, 8))
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-1000.0, 1000.0, 3)
    base = np.asarray(_lls(impl, b, r, reference=reference)["position"])
    moved = np.asarray(_lls(impl, b @ R.T + t, r, reference=reference)["position"])
    expect(
        np.allclose(moved, R @ base + t, atol=1e-5),
        "5.9-5.20",
        f"rotating and translating the layout moves the fix to {moved.tolist()}, "
        f"not {(R @ base + t).tolist()}",
    )


@property_case(CAP, "5.19", "coplanar_is_degenerate_in_3d")
@given(seed=seeds, n=st.integers(4, 12), solver=st.sampled_from(["normal", "pinv"]))
def test_coplanar_rejected(impl, seed, n, solver):
    rng = np.random.default_rng(seed)
    plane = Rotation.random(random_state=rng).as_matrix()
    b = np.column_stack([rng.uniform(-50, 50, (n, 2)), np.zeros(n)]) @ plane.T
    b += rng.uniform(-100, 100, 3)
    x = rng.uniform(-40.0, 40.0, 3)
    out = invoke(
        impl,
        "trilaterate_lls",
        {
            "beacons": b,
            "ranges": _ranges(b, x),
            "usable": None,
            "reference": "first",
            "known_height": None,
            "solver": solver,
        },
    )
    ok = (
        out.error is not None
        and out.error.kind == "degenerate_geometry"
        and out.error.argument == "beacons"
    )
    expect(
        ok,
        "5.19",
        f"{n} coplanar beacons in 3D must be degenerate_geometry naming "
        f"'beacons'; got {out.describe()}",
    )


@property_case(CAP, "5.9-5.20", "batch_matches_single_epochs")
@given(seed=seeds)
def test_batch_matches_single(impl, seed):
    rng = np.random.default_rng(seed)
    b = _layout(rng, 9)
    b[:, 2] = 5.0
    epochs = 6
    x = np.column_stack([rng.uniform(-30, 30, (epochs, 2)), np.full(epochs, 0.35)])
    r = _ranges(b[None], x[:, None, :]) * np.exp(rng.normal(0.0, 0.1, (epochs, 9)))
    usable = rng.random((epochs, 9)) < 0.5
    batch = call_ok(
        impl,
        "trilaterate_lls_batch",
        {"beacons": b, "ranges": r, "usable": usable, "reference": "first", "known_height": 0.35},
    )
    ok = [s == 0 for s in batch["status"]]
    expect(
        len(batch["status"]) == epochs and len(batch["positions"]) == sum(ok),
        "5.9-5.20",
        f"{epochs} epochs gave {len(batch['status'])} statuses and "
        f"{len(batch['positions'])} positions for {sum(ok)} ok epochs",
    )
    k = 0
    for e in range(epochs):
        single = invoke(
            impl,
            "trilaterate_lls",
            {
                "beacons": b,
                "ranges": r[e],
                "usable": usable[e].tolist(),
                "reference": "first",
                "known_height": 0.35,
                "solver": "normal",
            },
        )
        expect(
            single.ok == ok[e],
            "5.9-5.20",
            f"epoch {e}: batch status {batch['status'][e]}, single solve {single.describe()}",
        )
        if single.ok:
            expect(
                np.allclose(batch["positions"][k], single.result["position"], atol=1e-6),
                "5.9-5.20",
                f"epoch {e}: batch {batch['positions'][k]} vs single {single.result['position']}",
            )
            k += 1


@property_case(CAP, "5.21", "receiver_offset_rotates_with_the_vehicle")
@given(seed=seeds)
def test_receiver_to_vehicle(impl, seed):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=rng)
    p_v = rng.uniform(-100, 100, 3)
    t = rng.uniform(-3, 3, 3)
    got = call_ok(
        impl,
        "receiver_to_vehicle",
        {"p_receiver": rot.apply(t) + p_v, "R_v_w": rot.as_matrix(), "t_r_v": t},
    )["p_vehicle"]
    expect(
        np.allclose(got, p_v, atol=1e-9),
        "5.21",
        f"vehicle at {np.asarray(got).tolist()}, expected {p_v.tolist()}",
    )


@property_case(CAP, "5.2 ML", "ml_exact_on_exact_ranges")
@given(seed=seeds, noise=st.sampled_from(["log_normal", "gaussian"]))
def test_ml_exact(impl, seed, noise):
    rng = np.random.default_rng(seed)
    b = _layout(rng, 7)
    b[:, 2] = 5.0
    x = np.array([*rng.uniform(-30, 30, 2), 0.35])
    got = call_ok(
        impl,
        "trilaterate_ml",
        {
            "beacons": b,
            "ranges": _ranges(b, x),
            "usable": None,
            "known_height": 0.35,
            "noise": noise,
        },
    )["position"]
    expect(
        np.allclose(got, x, atol=1e-5),
        "5.2 ML",
        f"ML fix {np.asarray(got).tolist()} from exact ranges, truth {x.tolist()}",
    )


@property_case(CAP, "CRLB", "crlb_is_inverse_fisher")
@given(seed=seeds, a=st.floats(2.0, 6.0), sigma=st.floats(1.0, 10.0))
def test_crlb(impl, seed, a, sigma):
    rng = np.random.default_rng(seed)
    b = _layout(rng, 6)
    p = rng.uniform(-30, 30, 3)
    cov = np.asarray(
        call_ok(
            impl,
            "crlb",
            {"beacons": b, "position": p, "exponent": a, "sigma_db": sigma, "known_height": False},
        )["covariance"]
    )

    def rssi(q):  # eq 5.4 up to its constant
        return np.array([-10.0 * a * math.log10(math.dist(q, bi)) for bi in b])

    h = 1e-5
    J = np.column_stack([(rssi(p + h * e) - rssi(p - h * e)) / (2 * h) for e in np.eye(3)])
    want = np.linalg.inv(J.T @ J / sigma**2)
    expect(
        np.allclose(cov, want, rtol=1e-5, atol=1e-9 * np.abs(want).max()),
        "CRLB",
        f"bound {cov.tolist()} is not the inverse Fisher information {want.tolist()}",
    )
