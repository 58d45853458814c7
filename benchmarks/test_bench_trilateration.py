"""Speed of the batched trilateration, side by side with its per-epoch peers.

Run (one command, both groups, ratios printed with ``-s``)::

    OPENBLAS_NUM_THREADS=1 .venv/bin/pytest benchmarks/test_bench_trilateration.py \
        --benchmark-only -s

(The batched code calls no BLAS in its hot path; the variable keeps the
per-epoch peers' tiny LAPACK calls from spinning threads on a shared machine.)

Data: the 14-transmitter layout of thesis Table A.3, the thesis radio (Table
7.5), path loss exponent 6, per-link shadowing of 6 dB and the -85 dBm cut-off
of chapter 5.2, with the receiver (at the known height 0.35 m, eq 8.3) drawn
over the layout's area: every epoch has its own set of 6 to 14 usable
transmitters. All coordinates are coplanar (z = 5 m), so the 2D known-height
solve is the valid one.

Groups:

- ``lls``: :func:`agvloc.reference.trilateration.trilaterate_lls_batch` on 1e5
  epochs, against a Python loop calling ``numpy.linalg.lstsq`` on each epoch's
  thesis system (reference = first usable beacon, as Listing B.2).
- ``ml``: :func:`agvloc.reference.trilateration.trilaterate_ml_batch` on 1e5 epochs,
  against ``scipy.optimize.least_squares`` (``method="lm"``) called per epoch on
  the same log-range residual from the same start, on 1000 epochs.

Each benchmark stores ``epochs`` and ``epochs_per_second`` in ``extra_info``
(see ``--benchmark-json``); the batched ones also store and print
``speedup_vs_peer``. Answers are checked against the peer on shared epochs
(a correctness check, not a timing assertion).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.optimize import least_squares

from agvloc.fixtures.thesis import transmitter_layouts
from agvloc.reference.rssi import (
    CUTOFF_STATIONARY_DBM,
    draw_shadowing,
    ranges_from_rssi,
    received_power_dbm,
    thesis_radio,
)
from agvloc.reference.trilateration import (
    Status,
    ml_start_weights,
    trilaterate_lls_batch,
    trilaterate_ml_batch,
)

EPOCHS = 100_000
PEER_EPOCHS_LSTSQ = 20_000
PEER_EPOCHS_SCIPY = 1_000
EXPONENT = 6.0
SIGMA_DB = 6.0
HEIGHT = 0.35
BEACONS = np.asarray(transmitter_layouts()["stationary_14"].positions)

_RATES: dict[str, float] = {}


def _make_data(seed: int = 2020) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [
            rng.uniform(-60.0, -25.0, EPOCHS),
            rng.uniform(-105.0, -55.0, EPOCHS),
            np.full(EPOCHS, HEIGHT),
        ]
    )
    d = np.linalg.norm(x[:, None, :] - BEACONS[None, :, :], axis=2)
    radio = thesis_radio()
    rssi = received_power_dbm(
        d, radio, EXPONENT, draw_shadowing(d.shape, SIGMA_DB, rng, "per_link")
    )
    readings = ranges_from_rssi(rssi, radio, EXPONENT, CUTOFF_STATIONARY_DBM, above_reference="use")
    return x, readings.ranges, readings.usable


TRUTH, RANGES, USABLE = _make_data()


def _record(benchmark: Any, group: str, name: str, epochs: int) -> None:
    benchmark.extra_info["epochs"] = epochs
    stats = getattr(benchmark, "stats", None)
    if stats is None:  # --benchmark-disable: nothing was timed
        return
    rate = epochs / stats.stats.min
    benchmark.extra_info["epochs_per_second"] = rate
    _RATES[f"{group}:{name}"] = rate
    peer = _RATES.get(f"{group}:peer")
    if name == "batched" and peer:
        benchmark.extra_info["speedup_vs_peer"] = rate / peer
        print(
            f"\n[{group}] batched {rate:,.0f} epochs/s, peer {peer:,.0f} epochs/s, "
            f"ratio {rate / peer:.1f}x"
        )


# --------------------------------------------------------------------------
# LLS


def lstsq_loop(ranges: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Per-epoch thesis LLS (eqs 5.11-5.20, reference = first usable) with lstsq."""
    out = np.full((ranges.shape[0], 2), np.nan)
    for e in range(ranges.shape[0]):
        idx = np.flatnonzero(usable[e])
        if idx.size < 3:
            continue
        p0 = BEACONS[idx[0]]
        A = BEACONS[idx[1:]] - p0
        r = ranges[e, idx]
        b = 0.5 * (r[0] ** 2 - r[1:] ** 2 + np.sum(A**2, axis=1)) - A[:, 2] * (HEIGHT - p0[2])
        out[e] = np.linalg.lstsq(A[:, :2], b, rcond=None)[0] + p0[:2]
    return out


@pytest.mark.benchmark(group="lls")
def test_lls_peer_numpy_lstsq_loop(benchmark: Any) -> None:
    n = PEER_EPOCHS_LSTSQ
    result = benchmark.pedantic(lstsq_loop, args=(RANGES[:n], USABLE[:n]), rounds=3, iterations=1)
    _record(benchmark, "lls", "peer", n)
    assert np.all(np.isfinite(result))


@pytest.mark.benchmark(group="lls")
def test_lls_batched(benchmark: Any) -> None:
    result = benchmark.pedantic(
        trilaterate_lls_batch,
        args=(BEACONS, RANGES, USABLE),
        kwargs={"reference": "first", "known_height": HEIGHT},
        rounds=5,
        iterations=1,
    )
    _record(benchmark, "lls", "batched", EPOCHS)
    assert np.all(result.status == Status.OK)
    n = 2000
    np.testing.assert_allclose(
        result.positions[:n, :2], lstsq_loop(RANGES[:n], USABLE[:n]), atol=1e-6
    )


# --------------------------------------------------------------------------
# ML


def scipy_loop(
    ranges: np.ndarray, usable: np.ndarray, start: np.ndarray, tol: float = 1e-8
) -> np.ndarray:
    """Per-epoch ML on the log ranges with scipy.optimize.least_squares.

    ``tol`` is scipy's ``xtol = ftol = gtol`` (1e-8 is its default).
    """
    out = np.empty((ranges.shape[0], 2))
    dz2 = (HEIGHT - BEACONS[:, 2]) ** 2
    for e in range(ranges.shape[0]):
        idx = usable[e]
        p, y, z2 = BEACONS[idx, :2], np.log(ranges[e, idx]), dz2[idx]

        def residual(
            q: np.ndarray, p: np.ndarray = p, y: np.ndarray = y, z2: np.ndarray = z2
        ) -> np.ndarray:
            return np.asarray(y - 0.5 * np.log(np.sum((q - p) ** 2, axis=1) + z2))

        out[e] = least_squares(residual, start[e], method="lm", xtol=tol, ftol=tol, gtol=tol).x
    return out


# the batched ML's own start (weighted centroid LLS), given to scipy too
START = trilaterate_lls_batch(
    BEACONS,
    RANGES,
    USABLE,
    reference="mean",
    known_height=HEIGHT,
    weights=ml_start_weights(RANGES, USABLE),
).positions[:, :2]


@pytest.mark.benchmark(group="ml")
def test_ml_peer_scipy_least_squares_loop(benchmark: Any) -> None:
    n = PEER_EPOCHS_SCIPY
    result = benchmark.pedantic(
        scipy_loop, args=(RANGES[:n], USABLE[:n], START[:n]), rounds=2, iterations=1
    )
    _record(benchmark, "ml", "peer", n)
    assert np.all(np.isfinite(result))


@pytest.mark.benchmark(group="ml")
def test_ml_batched(benchmark: Any) -> None:
    result = benchmark.pedantic(
        trilaterate_ml_batch,
        args=(BEACONS, RANGES, USABLE),
        kwargs={"known_height": HEIGHT},
        rounds=3,
        iterations=1,
    )
    _record(benchmark, "ml", "batched", EPOCHS)
    converged = result.status == Status.OK
    assert converged.mean() > 0.999
    n = 300
    # the same local minimum from the same start: to 1 mm against the timed peer
    # (scipy's default tolerances stop early), to 1 micrometre against a tight one
    peer = scipy_loop(RANGES[:n], USABLE[:n], START[:n])
    assert np.max(np.linalg.norm(result.positions[:n, :2] - peer, axis=1)) < 1e-3
    tight = scipy_loop(RANGES[:n], USABLE[:n], START[:n], tol=1e-14)
    assert np.max(np.linalg.norm(result.positions[:n, :2] - tight, axis=1)) < 1e-6
