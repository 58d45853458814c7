"""Trilateration accuracy as a ratio to the Cramer-Rao bound (thesis 8.2.1 setting).

Usage::

    .venv/bin/python benchmarks/radio_accuracy.py [--epochs 20000] [--seed 2020]
        [--exponents 2 3 4 5 6] [--sigma-db 6] [--shadowing per_link|per_epoch]
        [--cutoff-dbm -85] [--json out.json]

For each stationary layout of thesis Appendix A (Tables A.1-A.3: 4, 8 and 14
transmitters at z = 5 m) and each path loss exponent, the receiver sits at the
stationary vehicle position of eq 8.3, (-37, -80) at height 0.35 m (Listing B.2
feeds the vehicle's own position to the RSSI model, so the receiver is at the
vehicle origin). Every epoch draws shadowing (per link by default: the model
the bound assumes), turns the RSSI of the thesis radio (Table 7.5) into ranges
(eq 5.5) and solves in 2D with the known height (the layouts are coplanar):

- ``LLS``: eqs 5.11-5.20 against the first beacon (Listing B.2) and against the
  centroid (``reference="mean"``);
- ``WLS``: the centroid system weighted by ``r_i^-4`` (the ML start,
  :func:`agvloc.reference.trilateration.ml_start_weights`);
- ``ML``: the batched maximum-likelihood fix on the log ranges.

``failed`` counts epochs without a fix (too few beacons after the cut-off) plus
ML epochs that did not converge in the iteration budget; RMSEs are over the
epochs that have one. ML is asymptotically efficient: it approaches the bound
when the per-link log-range noise ``sigma ln10 / (10 a)`` is small against the
geometry (large ``a``, many transmitters) and stays above it with 4
transmitters (2 redundant links) or ``a <= 3`` (0.46-0.69 in log range: the
ranges are off by a factor 1.6-2 at one sigma, a strongly non-linear regime
where the estimator is biased and the bound for unbiased estimators no longer
describes it).

It prints a markdown table of RMSE / sqrt(trace(CRLB)) (Patwari et al. 2003,
:func:`agvloc.reference.trilateration.crlb`) and writes the numbers as JSON with
``--json``. Without ``--cutoff-dbm`` every link is used (the bound is for all
links); with it, links at or below the cut-off are dropped and epochs with too
few left are counted as failures. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from agvloc.fixtures.thesis import transmitter_layouts
from agvloc.reference.rssi import (
    THESIS_SHADOWING_SIGMA_DB,
    draw_shadowing,
    ranges_from_rssi,
    received_power_dbm,
    thesis_radio,
)
from agvloc.reference.trilateration import (
    Status,
    crlb_rmse,
    ml_start_weights,
    trilaterate_lls_batch,
    trilaterate_ml_batch,
)

#: Stationary vehicle of eq 8.3 (x, y, z), metres.
VEHICLE = np.array([-37.0, -80.0, 0.35])
LAYOUT_NAMES = ("stationary_4", "stationary_8", "stationary_14")


def _rmse(positions: np.ndarray, ok: np.ndarray) -> float:
    err = positions[ok, :2] - VEHICLE[:2]
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if ok.any() else float("nan")


def evaluate(
    layout: str,
    exponent: float,
    *,
    epochs: int,
    sigma_db: float,
    shadowing: str,
    cutoff_dbm: float | None,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """RMSE of LLS and ML for one layout and exponent, and the bound."""
    beacons = np.asarray(transmitter_layouts()[layout].positions)
    radio = thesis_radio()
    d = np.tile(np.linalg.norm(beacons - VEHICLE, axis=1), (epochs, 1))
    x = draw_shadowing(d.shape, sigma_db, rng, shadowing)  # type: ignore[arg-type]
    rssi = received_power_dbm(d, radio, exponent, x)
    cut = float(np.min(rssi)) - 1.0 if cutoff_dbm is None else cutoff_dbm
    readings = ranges_from_rssi(rssi, radio, exponent, cut, above_reference="use")
    r, usable, h = readings.ranges, readings.usable, VEHICLE[2]
    lls_first = trilaterate_lls_batch(beacons, r, usable, reference="first", known_height=h)
    lls_mean = trilaterate_lls_batch(beacons, r, usable, reference="mean", known_height=h)
    lls_wls = trilaterate_lls_batch(
        beacons, r, usable, reference="mean", known_height=h, weights=ml_start_weights(r, usable)
    )
    ml = trilaterate_ml_batch(beacons, r, usable, known_height=h)
    bound = crlb_rmse(beacons, VEHICLE, exponent, sigma_db, known_height=True)
    ok_ml = ml.status == Status.OK
    row: dict[str, Any] = {
        "layout": layout,
        "transmitters": int(beacons.shape[0]),
        "exponent": exponent,
        "crlb_rmse_m": bound,
        "lls_first_rmse_m": _rmse(lls_first.positions, lls_first.ok),
        "lls_mean_rmse_m": _rmse(lls_mean.positions, lls_mean.ok),
        "lls_weighted_rmse_m": _rmse(lls_wls.positions, lls_wls.ok),
        "ml_rmse_m": _rmse(ml.positions, ok_ml),
        "ml_bias_m": float(np.linalg.norm(np.mean(ml.positions[ok_ml, :2], axis=0) - VEHICLE[:2]))
        if ok_ml.any()
        else float("nan"),
        "ml_not_converged": int(np.sum(ml.status == Status.NOT_CONVERGED)),
        "failed_epochs": int(np.sum(~lls_mean.ok)),
        "epochs": epochs,
    }
    for key in ("lls_first", "lls_mean", "lls_weighted", "ml"):
        row[f"{key}_ratio"] = row[f"{key}_rmse_m"] / bound
    return row


def markdown(rows: list[dict[str, Any]], header: str) -> str:
    lines = [
        header,
        "",
        "| layout | Tx | a | sqrt(tr CRLB) [m] | LLS first / bound | LLS mean / bound "
        "| WLS mean / bound | ML / bound | ML bias [m] | failed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['layout']} | {r['transmitters']} | {r['exponent']:g} | "
            f"{r['crlb_rmse_m']:.3f} | {r['lls_first_ratio']:.3f} | {r['lls_mean_ratio']:.3f} | "
            f"{r['lls_weighted_ratio']:.3f} | {r['ml_ratio']:.3f} | {r['ml_bias_m']:.3f} | "
            f"{r['failed_epochs'] + r['ml_not_converged']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--epochs", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=2020)
    parser.add_argument("--exponents", type=float, nargs="+", default=[2, 3, 4, 5, 6])
    parser.add_argument("--sigma-db", type=float, default=THESIS_SHADOWING_SIGMA_DB)
    parser.add_argument("--shadowing", choices=["per_link", "per_epoch"], default="per_link")
    parser.add_argument("--cutoff-dbm", type=float, default=None)
    parser.add_argument("--json", type=str, default=None, help="write the rows to this file")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    rows = []
    total = len(LAYOUT_NAMES) * len(args.exponents)
    t0 = time.perf_counter()
    for layout in LAYOUT_NAMES:
        for exponent in args.exponents:
            rows.append(
                evaluate(
                    layout,
                    exponent,
                    epochs=args.epochs,
                    sigma_db=args.sigma_db,
                    shadowing=args.shadowing,
                    cutoff_dbm=args.cutoff_dbm,
                    rng=rng,
                )
            )
            print(
                f"[{len(rows)}/{total}] {layout} a={exponent:g} ({time.perf_counter() - t0:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    cutoff = "none" if args.cutoff_dbm is None else f"{args.cutoff_dbm:g} dBm"
    header = (
        f"RMSE / sqrt(trace(CRLB)), 2D with known height, vehicle at (-37, -80, 0.35) (eq 8.3); "
        f"{args.shadowing} shadowing {args.sigma_db:g} dB, cut-off {cutoff}, "
        f"{args.epochs} epochs, seed {args.seed}"
    )
    print(markdown(rows, header))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"settings": vars(args), "rows": rows}, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
