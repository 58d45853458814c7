"""Reproduce the thesis's chapter-8 experiments end to end and compare with Tables 8.1-8.12.

Usage::

    python -m simulation.reproduce [--quick] [--seeds N] [--out DIR] [--shadowing MODE]

writes ``report.md``, ``report.json`` and PNG plots into ``DIR`` (default
``reports/reproduction/``). ``--seeds N`` is the number of Monte Carlo seeds of the indoor
runs (default 3; rendering makes them the expensive part); the outdoor runs use ``10 N``.
``--quick`` (CI) runs 1 indoor seed with the moving run's cameras at 3 frames/s and the
stationary runs shortened to 5 s, and 5 outdoor seeds.

What runs (:mod:`simulation.outdoor`, :mod:`simulation.indoor`, scenarios in
``simulation/scenarios/``) and how the parameters the thesis does not print are chosen
(:func:`fit_parameters`), every one reported with the result:

- **Path-loss exponent** ``a`` (eq 5.2, never printed): the value on a 0.05 grid over the
  range 2-6 of section 5.1 whose raw LLS mean error on the 8-transmitter stationary run is
  nearest Table 8.6's "Odometry" mean (2.8802 m), on fitting seeds disjoint from the
  evaluation seeds; Tables 8.5, 8.7, 8.9 and 8.10 then check it.
- **EKF measurement covariances** (not printed): the per-axis variance of the raw error,
  Wi-Fi (x, y) from the same fitting run, markers (x, y, yaw) from the indoor stationary run.
- **EKF process noise** Q (not printed): robot_localization's default, as a rate.
- **Initialization time** (8.1.1: "about 2-3 s"): 3 s; EKF statistics start after it, raw
  statistics cover the whole run; the moving runs stand still for it before driving.

Statistics are those of the thesis: mean, variance and standard deviation over time of the
planar position error ``sqrt(dx^2 + dy^2)`` [m] and of the absolute yaw error [rad], per seed;
the report gives their mean over seeds and, as the Monte Carlo spread, the standard deviation
over seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from simulation.indoor import IndoorParams, IndoorRun, refuse, run_indoor
from simulation.outdoor import OutdoorParams, OutdoorRun, fit_path_loss_exponent, run_outdoor
from simulation.scenario import Scenario, load_scenarios

__all__ = [
    "CASES",
    "Case",
    "RunConfig",
    "build_report",
    "error_stats",
    "fit_parameters",
    "main",
    "reproduce",
    "write_report",
]

FloatArray = NDArray[np.float64]

#: Seed offset of the fitting runs (disjoint from the evaluation seeds 0..N-1).
FIT_SEED_OFFSET = 10_000
#: The table whose raw mean error fixes the path-loss exponent.
FIT_TABLE = "8.6"


@dataclass(frozen=True)
class Case:
    """One thesis table and where its numbers come from in the reproduction."""

    table: str
    scenario: str
    quantity: str  # "position" or "orientation"
    thesis_method: str  # "lls" / "listing_b1"
    better_method: str  # "ml" / "corrected"


CASES: tuple[Case, ...] = (
    Case("8.1", "indoor_stationary", "position", "listing_b1", "corrected"),
    Case("8.2", "indoor_stationary", "orientation", "listing_b1", "corrected"),
    Case("8.3", "indoor_moving", "position", "listing_b1", "corrected"),
    Case("8.4", "indoor_moving", "orientation", "listing_b1", "corrected"),
    Case("8.5", "outdoor_stationary_4", "position", "lls", "ml"),
    Case("8.6", "outdoor_stationary_8", "position", "lls", "ml"),
    Case("8.7", "outdoor_stationary_14", "position", "lls", "ml"),
    Case("8.8", "outdoor_stationary_8", "orientation", "lls", "ml"),
    Case("8.9", "outdoor_moving_80", "position", "lls", "ml"),
    Case("8.10", "outdoor_moving_75", "position", "lls", "ml"),
    Case("8.11", "outdoor_moving_80", "orientation", "lls", "ml"),
    Case("8.12", "outdoor_moving_75", "orientation", "lls", "ml"),
)

#: The indoor stationary pose whose view matches section 8.1.1 (see its scenario file).
INDOOR_STATIONARY_VARIANT = "indoor_stationary_x80"


@dataclass(frozen=True)
class RunConfig:
    """How much to run: seeds, quick-mode reductions, shadowing model, worker processes."""

    indoor_seeds: int = 3
    outdoor_seeds: int = 30
    fit_seeds: int = 30
    quick: bool = False
    shadowing: str = "per_epoch"
    workers: int = 2

    @classmethod
    def from_args(cls, quick: bool, seeds: int | None, shadowing: str) -> RunConfig:
        if quick:
            n = 1 if seeds is None else seeds
            return cls(n, 5 * n, 5, True, shadowing)
        n = 3 if seeds is None else seeds
        return cls(n, 10 * n, 30, False, shadowing)


# --------------------------------------------------------------------------- statistics


def error_stats(errors: FloatArray) -> dict[str, Any]:
    """Thesis-form statistics of an (S, E) error array (NaN = no sample), per seed and summary.

    Per seed: mean, variance (ddof 0) and standard deviation over its finite samples.
    Summary: the mean over seeds of each, and their standard deviation over seeds (the Monte
    Carlo spread; 0 with one seed). ``samples`` counts the finite entries.
    """
    e = np.asarray(errors, dtype=np.float64)
    per: list[dict[str, float]] = []
    for row in e:
        v = row[np.isfinite(row)]
        if v.size:
            per.append({"mean": float(v.mean()), "variance": float(v.var()),
                        "std": float(v.std())})
    out: dict[str, Any] = {"samples": int(np.isfinite(e).sum()), "seeds_with_samples": len(per)}
    for key in ("mean", "variance", "std"):
        vals = np.array([p[key] for p in per])
        out[key] = float(vals.mean()) if vals.size else None
        out[f"{key}_mc_std"] = float(vals.std()) if vals.size else None
    return out


# --------------------------------------------------------------------------- fitting


def fit_parameters(
    scenarios: dict[str, Scenario], config: RunConfig
) -> tuple[OutdoorParams, dict[str, Any]]:
    """The path-loss exponent and the Wi-Fi covariance (module docstring), with the evidence."""
    from fixtures.thesis import result_tables

    target = result_tables()[FIT_TABLE].rows["odometry"]
    assert target is not None
    sc = scenarios["outdoor_stationary_8"]
    seeds = [FIT_SEED_OFFSET + i for i in range(config.fit_seeds)]
    shadowing = config.shadowing
    a, grid, means = fit_path_loss_exponent(sc, target.mean, seeds, shadowing=shadowing)  # type: ignore[arg-type]
    probe = run_outdoor(sc, OutdoorParams(a, shadowing=shadowing), seeds, "lls",  # type: ignore[arg-type]
                        ekf_enabled=False)
    d = probe.raw[..., :2] - probe.trajectory.positions[None, :, :2]
    var = np.nanvar(d.reshape(-1, 2), axis=0)
    params = OutdoorParams(a, wifi_variance_m2=(float(var[0]), float(var[1])),
                           shadowing=shadowing)  # type: ignore[arg-type]
    evidence = {
        "path_loss_exponent": a,
        "method": (f"grid 2.00-6.00 step 0.05 (section 5.1's range); raw LLS mean planar error "
                   f"on outdoor_stationary_8 over {len(seeds)} fitting seeds "
                   f"({seeds[0]}..{seeds[-1]}) nearest Table {FIT_TABLE} 'Odometry' mean "
                   f"{target.mean} m"),
        "grid": grid.tolist(),
        "grid_mean_error_m": means.tolist(),
        "wifi_variance_m2": [float(var[0]), float(var[1])],
        "wifi_variance_method": "per-axis variance of the raw LLS error of the fitting run",
    }
    return params, evidence


# --------------------------------------------------------------------------- indoor tasks


def _indoor_task(args: tuple[Scenario, IndoorParams, int, float | None]
                 ) -> tuple[IndoorRun, float]:
    scenario, params, seed, duration = args
    t0 = time.perf_counter()
    run = run_indoor(scenario, params, [seed], duration_s=duration)
    return run, time.perf_counter() - t0


def _merge_indoor(runs: Sequence[IndoorRun]) -> IndoorRun:
    first = runs[0]
    failures: dict[str, int] = {}
    for r in runs:
        for k, v in r.failures.items():
            failures[k] = failures.get(k, 0) + v

    def cat(get: Any) -> Any:
        return np.concatenate([get(r) for r in runs], axis=0)

    return IndoorRun(
        first.scenario, tuple(s for r in runs for s in r.seeds), first.trajectory,
        first.camera_step,
        {c: cat(lambda r, c=c: r.raw[c]) for c in first.raw},
        {c: cat(lambda r, c=c: r.ekf[c]) for c in first.ekf},
        cat(lambda r: r.settled), failures, cat(lambda r: r.detections),
        cat(lambda r: r.gyro), cat(lambda r: r.accel),
    )


def _marker_variance(run: IndoorRun) -> tuple[float, float, float]:
    """Per-axis variance of the corrected chain's raw (x, y, yaw) error (the indoor R)."""
    raw = run.raw["corrected"]
    truth = np.column_stack([run.trajectory.positions[:, :2], run.trajectory.rpy[:, 2]])
    d = raw - truth[None]
    d[..., 2] = np.angle(np.exp(1j * d[..., 2]))
    flat = d.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    if flat.shape[0] < 2:
        return IndoorParams().marker_variance
    v = np.maximum(flat.var(axis=0), 1e-8)
    return float(v[0]), float(v[1]), float(v[2])


# --------------------------------------------------------------------------- the run


def reproduce(config: RunConfig, out_dir: Path, *, progress: bool = True) -> dict[str, Any]:
    """Run every case, write the report, JSON and plots into ``out_dir``; return the JSON."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    scenarios = load_scenarios()
    out_dir.mkdir(parents=True, exist_ok=True)
    indoor_names = ["indoor_stationary", INDOOR_STATIONARY_VARIANT, "indoor_moving"]
    outdoor_names = sorted({c.scenario for c in CASES if c.scenario.startswith("outdoor")})
    n_tasks = 1 + 2 * len(outdoor_names) + len(indoor_names) * config.indoor_seeds
    bar = tqdm(total=n_tasks, desc="chapter 8", unit="run", disable=not progress,
               file=sys.stderr)

    bar.set_postfix_str("fitting the path-loss exponent")
    outdoor_params, fit = fit_parameters(scenarios, config)
    bar.update(1)

    outdoor_runs: dict[tuple[str, str], OutdoorRun] = {}
    seeds = list(range(config.outdoor_seeds))
    for name in outdoor_names:
        for est in ("lls", "ml"):
            bar.set_postfix_str(f"{name} {est}")
            outdoor_runs[(name, est)] = run_outdoor(scenarios[name], outdoor_params, seeds, est)
            bar.update(1)

    ablations = _ablations(scenarios, outdoor_params, seeds)

    base = IndoorParams()
    tasks = []
    for name in indoor_names:
        sc = scenarios[name]
        stride = 5 if (config.quick and sc.motion == "moving") else 1
        duration = 5.0 if (config.quick and sc.motion == "stationary") else None
        p = replace(base, camera_stride=stride)
        for seed in range(config.indoor_seeds):
            tasks.append((name, (sc, p, seed, duration)))
    results: dict[str, list[IndoorRun]] = {n: [] for n in indoor_names}
    timing: list[tuple[str, int, float]] = []
    bar.set_postfix_str("indoor: render, detect, chain")
    if config.workers > 1:
        # spawn, not fork: a forked child inherits the parent's OSMesa/pyrender state (any
        # renderer the caller used before) and can deadlock in it
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=config.workers, mp_context=ctx) as pool:
            futures = [(n, pool.submit(_indoor_task, a)) for n, a in tasks]
            for n, fut in futures:
                run, seconds = fut.result()
                results[n].append(run)
                timing.append((n, int(run.camera_step.sum()), seconds))
                bar.update(1)
    else:
        for n, a in tasks:
            run, seconds = _indoor_task(a)
            results[n].append(run)
            timing.append((n, int(run.camera_step.sum()), seconds))
            bar.update(1)
    indoor_runs = {n: _merge_indoor(r) for n, r in results.items()}
    marker_var = _marker_variance(indoor_runs[INDOOR_STATIONARY_VARIANT])
    indoor_params = replace(base, marker_variance=marker_var)
    indoor_runs = {n: refuse(r, indoor_params) for n, r in indoor_runs.items()}
    bar.set_postfix_str("report")
    bar.close()

    elapsed = time.perf_counter() - t_start
    doc = build_report(
        config=asdict(config),
        outdoor_params=outdoor_params,
        indoor_params=indoor_params,
        fit=fit,
        outdoor_runs=outdoor_runs,
        indoor_runs=indoor_runs,
        cases=CASES,
        variant=INDOOR_STATIONARY_VARIANT,
        elapsed_s=elapsed,
        environment={"python": platform.python_version(), "machine": platform.machine(),
                     "cpus": os.cpu_count()},
    )
    doc["ablations"] = ablations
    steps = sum(k for _, k, _ in timing)
    seconds = sum(t for _, _, t in timing)
    doc["speed"] = {
        "indoor_camera_steps": steps,
        "indoor_worker_seconds": seconds,
        "simulated_steps_per_second_per_worker": steps / seconds if seconds > 0 else None,
        "note": ("each step renders the three cameras, adds the noise, detects and runs the "
                 "three chains (the Listing B.1 column estimates every pose twice); the "
                 "vehicle-side cost against the 15 steps/s budget is measured by "
                 "benchmarks/test_bench_pipeline.py"),
    }
    write_report(doc, outdoor_runs, indoor_runs, out_dir)
    return doc


def _ablations(scenarios: dict[str, Scenario], params: OutdoorParams, seeds: Sequence[int]
               ) -> list[dict[str, Any]]:
    """Outdoor variants that explain the differences: one switch at a time, same seeds."""
    out = []
    sc = scenarios["outdoor_moving_80"]
    for label, p in (("centripetal term removed (default)", params),
                     ("accelerometer fused raw (robot_localization)",
                      replace(params, compensate_centripetal=False))):
        run = run_outdoor(sc, p, seeds, "lls")
        out.append({"scenario": sc.name, "variant": label, "row": "odometry_imu",
                    "estimator": "lls", "mean_error_m": error_stats(run.ekf_error)["mean"]})
    for name in ("outdoor_stationary_8", "outdoor_stationary_14"):
        for shadowing in ("per_epoch", "per_link"):
            p = replace(params, shadowing=shadowing)
            for est in ("lls", "ml"):
                run = run_outdoor(scenarios[name], p, seeds, est, ekf_enabled=False)
                out.append({"scenario": name, "variant": f"shadowing {shadowing}",
                            "row": "odometry", "estimator": est,
                            "mean_error_m": error_stats(run.raw_error)["mean"]})
    return out


# --------------------------------------------------------------------------- report


def _method_errors(case: Case, method: str, row: str, outdoor: dict[tuple[str, str], OutdoorRun],
                   indoor: dict[str, IndoorRun], scenario: str) -> FloatArray | None:
    """The (S, E) error array of a table row ("odometry" raw, "odometry_imu" EKF)."""
    if scenario.startswith("outdoor"):
        run = outdoor[(scenario, method)]
        if case.quantity == "position":
            return run.raw_error if row == "odometry" else run.ekf_error
        return None if row == "odometry" else run.ekf_yaw_error
    irun = indoor[scenario]
    chain = method  # "listing_b1" / "corrected"
    if case.quantity == "position":
        return (irun.raw_position_error(chain) if row == "odometry"  # type: ignore[arg-type]
                else irun.ekf_position_error(chain))  # type: ignore[arg-type]
    return (irun.raw_yaw_error(chain) if row == "odometry"  # type: ignore[arg-type]
            else irun.ekf_yaw_error(chain))  # type: ignore[arg-type]


def _params_json(p: Any) -> dict[str, Any]:
    out = {}
    for k, v in asdict(p).items():
        out[k] = np.diag(v).tolist() if k == "process_noise" else v
    return out


def build_report(
    *,
    config: dict[str, Any],
    outdoor_params: OutdoorParams,
    indoor_params: IndoorParams,
    fit: dict[str, Any],
    outdoor_runs: dict[tuple[str, str], OutdoorRun],
    indoor_runs: dict[str, IndoorRun],
    cases: Sequence[Case],
    variant: str,
    elapsed_s: float,
    environment: dict[str, Any],
) -> dict[str, Any]:
    """The ``report.json`` document: parameters, every table next to the thesis, failures."""
    from fixtures.thesis import result_tables

    printed = result_tables()
    tables = []
    for case in cases:
        t = printed[case.table]
        scen = variant if case.scenario == "indoor_stationary" else case.scenario
        rows: dict[str, Any] = {}
        for row in ("odometry", "odometry_imu"):
            thesis = t.rows[row]
            entry: dict[str, Any] = {
                "thesis": None if thesis is None else
                {"mean": thesis.mean, "variance": thesis.variance, "std": thesis.std},
                "thesis_printed": None if thesis is None else dict(thesis.printed),
            }
            for label, method in (("reproduction", case.thesis_method),
                                  ("better", case.better_method)):
                err = _method_errors(case, method, row, outdoor_runs, indoor_runs, scen)
                entry[label] = None if err is None else {"method": method, **error_stats(err)}
            if case.scenario.startswith("indoor"):
                err = _method_errors(case, "printed", row, outdoor_runs, indoor_runs, scen)
                entry["printed_equations"] = None if err is None else {
                    "method": "printed", **error_stats(err)}
            if case.scenario == "indoor_stationary":
                err = _method_errors(case, case.thesis_method, row, outdoor_runs, indoor_runs,
                                     "indoor_stationary")
                entry["printed_pose"] = None if err is None else error_stats(err)
            rows[row] = entry
        tables.append({"table": case.table, "title": t.title, "scenario": case.scenario,
                       "simulated_scenario": scen, "quantity": case.quantity, "unit": t.unit,
                       "rows": rows})
    failures: dict[str, Any] = {}
    for (name, est), run in outdoor_runs.items():
        failures.setdefault(name, {})[est] = {
            "epochs": int(run.status.size), "failed": run.failures(),
            "mean_heard": float(run.heard.mean()),
        }
    for name, irun in indoor_runs.items():
        steps = int(irun.camera_step.sum()) * len(irun.seeds)
        failures[name] = {"camera_steps": steps, "failed": dict(irun.failures),
                          "mean_detections": float(irun.detections[:, irun.camera_step].mean())}
    return {
        "schema": "agvloc.reproduction", "version": 1,
        "config": config, "elapsed_s": elapsed_s, "environment": environment,
        "parameters": {"outdoor": _params_json(outdoor_params),
                       "indoor": _params_json(indoor_params), "fit": fit,
                       "indoor_marker_variance_method":
                           f"per-axis variance of the corrected chain's raw error on {variant}"},
        "tables": tables, "failures": failures,
    }


def _fmt(v: float | None, sig: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    if v == 0:
        return "0"
    if abs(v) < 1e-3 or abs(v) >= 1e4:
        return f"{v:.{sig - 1}e}"
    return f"{v:.{sig}f}" if abs(v) < 1 else f"{v:.{max(sig - 1, 1)}f}"


def _cell(stats: dict[str, Any] | None, key: str) -> str:
    if stats is None or stats.get(key) is None:
        return "n/a"
    spread = stats.get(f"{key}_mc_std")
    return f"{_fmt(stats[key])} ± {spread:.2g}" if spread else _fmt(stats[key])


def _plots(outdoor: dict[tuple[str, str], OutdoorRun], indoor: dict[str, IndoorRun],
           doc: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: list[str] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=80)
        plt.close(fig)
        names.append(name)

    fit = doc["parameters"]["fit"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(fit["grid"], fit["grid_mean_error_m"], ".-", label="raw LLS mean error")
    ax.axhline(2.8802, color="k", ls="--", label="Table 8.6 Odometry mean")
    ax.axvline(fit["path_loss_exponent"], color="r", ls=":", label="chosen exponent")
    ax.set_xlabel("path-loss exponent a")
    ax.set_ylabel("mean planar error [m]")
    ax.set_title("Fitting the path-loss exponent (outdoor_stationary_8)")
    ax.legend()
    save(fig, "fit_path_loss_exponent.png")

    def path_and_error(name: str, t: FloatArray, truth: FloatArray, series: dict[str, FloatArray],
                       err: dict[str, FloatArray], yaw_err: dict[str, FloatArray],
                       fig_ref: str) -> None:
        fig, ax = plt.subplots(figsize=(6.5, 5))
        ax.plot(truth[:, 0], truth[:, 1], "k-", lw=2, label="truth")
        for label, xy in series.items():
            style = "." if "raw" in label else "-"
            ax.plot(xy[:, 0], xy[:, 1], style, ms=3, label=label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{name}: position, seed 0 (cf. {fig_ref})")
        ax.legend(fontsize=8)
        save(fig, f"{name}_position.png")
        fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
        for label, e in err.items():
            axes[0].plot(t, e, "." if "raw" in label else "-", ms=3, label=label)
        axes[0].set_ylabel("position error [m]")
        axes[0].legend(fontsize=8)
        for label, e in yaw_err.items():
            axes[1].plot(t, e, "." if "raw" in label else "-", ms=3, label=label)
        axes[1].set_ylabel("|yaw error| [rad]")
        axes[1].legend(fontsize=8)
        axes[1].set_xlabel("time [s]")
        axes[0].set_title(f"{name}: errors against time, seed 0")
        save(fig, f"{name}_error.png")

    fig_refs = {"outdoor_stationary_4": "Fig. 8.8", "outdoor_stationary_8": "Figs. 8.9, 8.12",
                "outdoor_stationary_14": "Fig. 8.10", "outdoor_moving_80": "Figs. 8.13, 8.15",
                "outdoor_moving_75": "Figs. 8.14, 8.16", "indoor_stationary": "Figs. 8.1-8.5",
                "indoor_stationary_x80": "Figs. 8.1-8.5", "indoor_moving": "Figs. 8.6-8.7"}
    for name in sorted({n for n, _ in outdoor}):
        lls, ml = outdoor[(name, "lls")], outdoor[(name, "ml")]
        tr = lls.trajectory
        path_and_error(
            name, tr.times, tr.positions,
            {"raw LLS (thesis)": lls.raw[0], "EKF + LLS": lls.ekf_xy[0], "EKF + ML": ml.ekf_xy[0]},
            {"raw LLS (thesis)": lls.raw_error[0], "raw ML": ml.raw_error[0],
             "EKF + LLS": lls.ekf_error[0], "EKF + ML": ml.ekf_error[0]},
            {"EKF + LLS": lls.ekf_yaw_error[0]}, fig_refs.get(name, ""))
    for name, run in indoor.items():
        tr = run.trajectory
        if not np.any(np.isfinite(run.raw["corrected"])):
            continue
        path_and_error(
            name, tr.times, tr.positions,
            {"raw markers (corrected)": run.raw["corrected"][0],
             "EKF (corrected)": run.ekf["corrected"][0]},
            {"raw (Listing B.1)": run.raw_position_error("listing_b1")[0],
             "raw (corrected)": run.raw_position_error("corrected")[0],
             "EKF (corrected)": run.ekf_position_error("corrected")[0]},
            {"raw (Listing B.1)": run.raw_yaw_error("listing_b1")[0],
             "raw (corrected)": run.raw_yaw_error("corrected")[0],
             "EKF (Listing B.1)": run.ekf_yaw_error("listing_b1")[0],
             "EKF (corrected)": run.ekf_yaw_error("corrected")[0]},
            fig_refs.get(name, ""))
    # Figure 8.11: mean error against the number of transmitters
    counts = [4, 8, 14]
    tables = {t["table"]: t for t in doc["tables"]}
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for row, label in (("odometry", "Wi-Fi only"), ("odometry_imu", "EKF")):
        th = [tables[k]["rows"][row]["thesis"]["mean"] for k in ("8.5", "8.6", "8.7")]
        rp = [tables[k]["rows"][row]["reproduction"]["mean"] for k in ("8.5", "8.6", "8.7")]
        bt = [tables[k]["rows"][row]["better"]["mean"] for k in ("8.5", "8.6", "8.7")]
        ax.plot(counts, th, "o--", label=f"thesis, {label}")
        ax.plot(counts, rp, "s-", label=f"reproduction LLS, {label}")
        ax.plot(counts, bt, "^:", label=f"ML, {label}")
    ax.set_xlabel("number of transmitters")
    ax.set_ylabel("mean position error [m]")
    ax.set_title("Mean error against transmitters (cf. Fig. 8.11)")
    ax.legend(fontsize=7)
    save(fig, "transmitters_mean_error.png")
    return names


def write_report(doc: dict[str, Any], outdoor: dict[tuple[str, str], OutdoorRun],
                 indoor: dict[str, IndoorRun], out: Path) -> None:
    """Write ``report.md``, ``report.json`` and the PNG plots into ``out``."""
    doc["plots"] = _plots(outdoor, indoor, doc, out)
    (out / "report.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    (out / "report.md").write_text(_markdown(doc), encoding="utf-8")


def _markdown(doc: dict[str, Any]) -> str:
    cfg = doc["config"]
    par = doc["parameters"]
    fit = par["fit"]
    o, i = par["outdoor"], par["indoor"]
    lines = [
        "# The thesis's chapter 8, reproduced",
        "",
        "Generated by `python -m simulation.reproduce"
        + (" --quick" if cfg["quick"] else "") + f"` in {doc['elapsed_s']:.0f} s "
        f"({doc['environment']['cpus']} CPUs, Python {doc['environment']['python']}). "
        f"Monte Carlo: {cfg['indoor_seeds']} indoor seeds, {cfg['outdoor_seeds']} outdoor seeds "
        f"(seeds 0..N-1); shadowing `{cfg['shadowing']}`."
        + (" **Quick mode**: indoor moving cameras at 3 frames/s, stationary runs 5 s; "
           "numbers are indicative only." if cfg["quick"] else ""),
        "",
        "Each cell is the mean over seeds of the per-seed statistic, ± its standard deviation "
        "over seeds (the Monte Carlo spread). Position errors are planar, "
        "`sqrt(dx^2 + dy^2)` [m]; orientation errors `|yaw error|` [rad]; variances in unit^2 "
        "(the thesis prints \"[m]\" for all, errata). \"Odometry\" is the raw estimate "
        "(markers or Wi-Fi alone, whole run), \"Odometry and IMU\" the EKF (after the "
        "initialization time).",
        "",
        "Rerun: `python -m simulation.reproduce [--quick] [--seeds N] [--out DIR] "
        "[--shadowing per_epoch|per_link]`; scenarios in `simulation/scenarios/*.json`.",
        "",
        "## At a glance: mean errors",
        "",
        "| table | scenario | quantity | row | thesis | reproduction (thesis method) | "
        "better method |",
        "|---|---|---|---|---|---|---|",
        *_glance(doc),
        "",
        "## Parameters the thesis does not print",
        "",
        "| parameter | value | how it was chosen |",
        "|---|---|---|",
        f"| path-loss exponent a (eq 5.2) | {fit['path_loss_exponent']:.2f} | {fit['method']} "
        "(plot `fit_path_loss_exponent.png`); the other outdoor tables check it |",
        f"| EKF Wi-Fi R (x, y) | {_fmt(o['wifi_variance_m2'][0])}, {_fmt(o['wifi_variance_m2'][1])}"
        f" m^2 | {fit['wifi_variance_method']} |",
        f"| EKF marker R (x, y, yaw) | {', '.join(_fmt(v) for v in i['marker_variance'])} "
        f"(m^2, m^2, rad^2) | {par['indoor_marker_variance_method']} |",
        "| EKF Q | robot_localization default, diag "
        f"{', '.join(_fmt(v, 2) for v in o['process_noise'])} per s | the node the thesis ran "
        "(`ekf_localization_node`), configuration not printed |",
        f"| initialization time | {o['settling_s']:g} s | upper end of section 8.1.1's "
        "\"about 2-3 s\"; moving runs stand still for it before driving |",
        f"| IMU noise | std {o['imu_noise_std']:g} on rates and accelerations, exact "
        f"orientation fused with variance {o['imu_yaw_variance']:g} | section 7.3.2's "
        "N(0, 0.1) read as a std; ideal IMU (6.4.1) |",
        "| receiver offset T_r^v | 0 | Listing B.2 computes the RSSI from the vehicle pose |",
        "| indoor stationary pose | (80, 13) | see \"Differences\": at the printed (65, 13) no "
        "marker passes the gates |",
        "",
        "## Results next to Tables 8.1-8.12",
        "",
    ]
    for t in doc["tables"]:
        rows = t["rows"]
        rep = rows["odometry_imu"]["reproduction"]
        better = rows["odometry_imu"]["better"]
        m_rep = rep["method"] if rep else ""
        m_bet = better["method"] if better else ""
        names = {"lls": "LLS (thesis)", "ml": "ML", "listing_b1": "Listing B.1, Gazebo K (thesis)",
                 "corrected": "corrected chain"}
        extra = "printed_equations" in rows["odometry"]
        lines += [f"### Table {t['table']}: {t['title']}", "",
                  f"Scenario `{t['simulated_scenario']}`, {t['quantity']} [{t['unit']}].", "",
                  f"| row | statistic | thesis | {names.get(m_rep, m_rep)} | "
                  f"{names.get(m_bet, m_bet)} |" + (" eqs 4.4-4.10 as printed |" if extra else ""),
                  "|---|---|---|---|---|" + ("---|" if extra else "")]
        for row, label in (("odometry", "Odometry"), ("odometry_imu", "Odometry and IMU")):
            e = rows[row]
            if e["thesis"] is None and e["reproduction"] is None:
                continue
            for key in ("mean", "variance", "std"):
                th = "not printed" if e["thesis"] is None else e["thesis_printed"][key]
                lines.append(f"| {label} | {key} | {th} | {_cell(e['reproduction'], key)} | "
                             f"{_cell(e['better'], key)} |"
                             + (f" {_cell(e['printed_equations'], key)} |" if extra else ""))
        if "printed_pose" in rows["odometry"]:
            pp = rows["odometry"]["printed_pose"]
            lines += ["", f"At the printed pose (65, 13): {pp['samples'] if pp else 0} raw "
                      "estimates (every step is a localization failure, see below)."]
        lines.append("")
    lines += ["## Localization failures", "",
              "| scenario | method | epochs / camera steps | failed (by cause) | mean heard / "
              "detected |", "|---|---|---|---|---|"]
    for name, f in doc["failures"].items():
        if "camera_steps" in f:
            lines.append(f"| {name} | both chains | {f['camera_steps']} | "
                         f"{f['failed'] or 'none'} | {f['mean_detections']:.2f} detections |")
        else:
            for est, g in f.items():
                lines.append(f"| {name} | {est} | {g['epochs']} | {g['failed'] or 'none'} | "
                             f"{g['mean_heard']:.2f} transmitters |")
    if doc.get("ablations"):
        lines += ["", "## Ablations (outdoor, one switch at a time, same seeds)", "",
                  "| scenario | variant | row | estimator | mean error [m] |",
                  "|---|---|---|---|---|"]
        for a in doc["ablations"]:
            lines.append(f"| {a['scenario']} | {a['variant']} | {a['row']} | {a['estimator']} "
                         f"| {_fmt(a['mean_error_m'])} |")
    sp = doc.get("speed")
    if sp and sp.get("simulated_steps_per_second_per_worker"):
        lines += ["", "## Speed", "",
                  f"The indoor runs simulated {sp['indoor_camera_steps']} camera steps in "
                  f"{sp['indoor_worker_seconds']:.0f} worker-seconds: "
                  f"{sp['simulated_steps_per_second_per_worker']:.1f} steps/s per worker "
                  f"({sp['note']}). Real time is 15 steps/s (three cameras at 15 frames/s, "
                  "Table 7.3). Run `pytest benchmarks/test_bench_pipeline.py "
                  "--benchmark-group-by=group -s` for the per-stage and vehicle-side costs "
                  "beside OpenCV's ArucoDetector."]
    lines += ["", "## Plots", ""]
    for p in doc.get("plots", []):
        lines += [f"![{p}]({p})", ""]
    lines += _differences(doc)
    return "\n".join(lines) + "\n"


def _glance(doc: dict[str, Any]) -> list[str]:
    out = []
    for t in doc["tables"]:
        for row, label in (("odometry", "Odometry"), ("odometry_imu", "Odometry and IMU")):
            e = t["rows"][row]
            if e["thesis"] is None:
                continue
            rep, bet = e["reproduction"], e["better"]
            out.append(
                f"| {t['table']} | {t['simulated_scenario']} | {t['quantity']} [{t['unit']}] "
                f"| {label} | {e['thesis_printed']['mean']} | {_cell(rep, 'mean')} "
                f"({rep['method'] if rep else ''}) | {_cell(bet, 'mean')} "
                f"({bet['method'] if bet else ''}) |")
    return out


def _differences(doc: dict[str, Any]) -> list[str]:
    t = {x["table"]: x for x in doc["tables"]}

    def m(table: str, row: str, col: str = "reproduction") -> str:
        e = t[table]["rows"][row].get(col)
        return _fmt(e["mean"]) if e else "n/a"

    a = doc["parameters"]["fit"]["path_loss_exponent"]
    return [
        "## Differences from the thesis, explained",
        "",
        f"- **Outdoor, Wi-Fi alone** (Tables 8.5-8.7, 8.9, 8.10). With the exponent fitted on "
        f"Table 8.6 (a = {a:.2f}), the LLS means are {m('8.5', 'odometry')}, "
        f"{m('8.6', 'odometry')}, "
        f"{m('8.7', 'odometry')} m for 4, 8, 14 transmitters (thesis 3.7041, 2.8802, 1.9768) and "
        f"{m('8.9', 'odometry')}, {m('8.10', 'odometry')} m moving (thesis 4.7367, 3.3154): the "
        "shared per-epoch shadowing of Listing B.2 and LLS explain the thesis's numbers and "
        "their trend. The remaining gaps are the thesis's single run (its own Monte Carlo "
        "spread is the ± here) and the unprinted path and timing.",
        f"- **Maximum likelihood** lowers the raw error where enough transmitters are heard "
        f"({m('8.6', 'odometry', 'better')} and {m('8.7', 'odometry', 'better')} m for 8 and 14). "
        "With Listing B.2's shadowing every range is scaled by the same factor, a common-mode "
        "error that ML (which assumes independent links) cannot average out with few links; "
        "with 4 transmitters it can be worse than LLS. Rerun with `--shadowing per_link` for "
        "the textbook model. An estimator that fits the common offset as a fourth unknown "
        "(possible with 4 or more transmitters) would remove Listing B.2's shadowing entirely.",
        f"- **Outdoor EKF** (rows \"Odometry and IMU\"): {m('8.5', 'odometry_imu')}, "
        f"{m('8.6', 'odometry_imu')}, {m('8.7', 'odometry_imu')} m stationary (thesis 1.3491, "
        f"0.9883, 0.8181), {m('8.9', 'odometry_imu')} and {m('8.10', 'odometry_imu')} m moving "
        "(thesis 2.1041, 1.7739). The EKF's R is the raw fixes' own variance here; the "
        "thesis's R is not printed, and an R below the fixes' real scatter (the filter then "
        "averages over fewer epochs) gives a larger error. The accelerometer is fused with the "
        "centripetal term removed (robot_localization fuses it raw, which integrates "
        "v^2 kappa into a lateral velocity in every turn; see the ablations).",
        f"- **Outdoor orientation** (Tables 8.8, 8.11, 8.12): {m('8.8', 'odometry_imu')}, "
        f"{m('8.11', 'odometry_imu')}, {m('8.12', 'odometry_imu')} rad (thesis 7.4941e-4, 0.0028, "
        "0.0059). The thesis's 8.8 row is a nearly constant offset (std 2.7e-5 rad against a "
        "mean of 7.5e-4), which no zero-mean noise produces; the printed yaw 1.57 differs from "
        "pi/2 by 7.96e-4 rad, a plausible source if the IMU reported pi/2.",
        "- **Indoor stationary** (Tables 8.1, 8.2): at the printed pose (65, 13, yaw 0) the "
        "printed marker map (Tables A.5-A.6) offers no marker that passes the 1 rad gate: the "
        "right and left cameras see bare wall (tags 5 and 12 are just outside the 80 degree "
        "field of view) and the front camera sees tag 6 edge-on (planar angle pi/2) and tags "
        "0, 3, 9, 16 at 35-38 m (under 14 px, unreadable, and beyond 20 m). Every step is a "
        "localization failure. Section 8.1.1's description (two top tags at 0.43 rad in the "
        "left camera) matches the printed map at x = 80 m (tags 12 and 14 at +-5 m, "
        "0.44 rad), so the tables are compared with that pose: "
        f"{m('8.1', 'odometry')} m raw and {m('8.1', 'odometry_imu')} m EKF (thesis 0.3869, "
        "0.2282).",
        f"- **Indoor accuracy**: the raw marker errors ({m('8.3', 'odometry')} m moving, thesis "
        "0.3748) are far below the thesis's: the renderer has no motion blur, no lens effects "
        "and exact intrinsics, and the project's detector refines corners on the edges "
        "(sub-pixel) where ar_track_alvar in Gazebo returned noisier poses. The thesis's own "
        "analysis (errors grow with tag distance and off-axis angle, and in the hard turn) holds "
        "qualitatively; see the error plots.",
        "- **Listing B.1 vs the corrected chain vs the printed equations**: the thesis column "
        "reads the corners with the K of Gazebo's `camera_info` (cx = cy = 400.5, while "
        "Gazebo renders a centred frustum, 399.5: a 1 px shift, 2.5 cm at 12 m) and chains "
        "them with Listing B.1, whose translation is right (its 4x4 inverse supplies eq 4.4's "
        "missing minus) and whose `quaternion_matrix_function` sign error ([2, 1]) bends the "
        "yaw of a level vehicle only to second order in the view angle (tests: nothing at "
        "0.05 rad, over 1e-3 rad at 0.3 rad). The listing also keeps the *last* accepted "
        "detection of a step (sometimes a far or ambiguous marker) where the corrected "
        "pipeline averages the unambiguous ones. The third column, eqs 4.4-4.10 exactly as "
        f"printed, is off by {m('8.1', 'odometry', 'printed_equations')} m standing and "
        f"{m('8.3', 'odometry', 'printed_equations')} m moving (yaw "
        f"{m('8.4', 'odometry', 'printed_equations')} rad): the missing minus of 4.4, the sum "
        "of 4.6 and the product order of 4.8 are not cosmetic.",
        "- **Timing**: at the printed 5 m/s the indoor S path (113 m) takes 23 s after the "
        "3 s hold, against the 45-52 s of the thesis's figures; eq 8.2's speed is flagged "
        "doubtful (5 km/h would take 82 s). The outdoor turns fall at 7.6-11.4 s and "
        "16.5-20.3 s, near the thesis's 9-13 s and 17-22 s.",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m simulation.reproduce",
        description="Reproduce the thesis's chapter-8 experiments (Tables 8.1-8.12).",
    )
    parser.add_argument("--quick", action="store_true", help="CI mode (about a minute)")
    parser.add_argument("--seeds", type=int, default=None,
                        help="indoor Monte Carlo seeds (default 3, quick 1); outdoor uses 10x")
    parser.add_argument("--out", type=Path, default=Path("reports/reproduction"),
                        help="output folder (default reports/reproduction)")
    parser.add_argument("--shadowing", choices=("per_epoch", "per_link"), default="per_epoch",
                        help="shadowing draw: per epoch shared by all links (Listing B.2, "
                        "default) or per link")
    parser.add_argument("--workers", type=int, default=2, help="processes for the indoor runs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.seeds is not None and args.seeds < 1:
        parser.error("--seeds must be >= 1")
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    config = replace(RunConfig.from_args(args.quick, args.seeds, args.shadowing),
                     workers=args.workers)
    doc = reproduce(config, args.out, progress=not args.no_progress)
    print(f"wrote {args.out / 'report.md'} ({doc['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
