"""The reproduction command: statistics, the quick run's report, the CLI's bad input."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agvloc.fixtures.thesis import result_tables
from agvloc.simulation.chapter8.discrepancies import unsourced_numbers
from agvloc.simulation.chapter8.reproduce import CASES, error_stats, main


def test_error_stats_hand_worked() -> None:
    # seed 0: errors 1, 2, 3 -> mean 2, variance 2/3; seed 1: 2, 2, NaN -> mean 2, var 0
    e = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, np.nan]])
    s = error_stats(e)
    assert s["samples"] == 5 and s["seeds_with_samples"] == 2
    assert s["mean"] == pytest.approx(2.0) and s["mean_mc_std"] == pytest.approx(0.0)
    assert s["variance"] == pytest.approx((2.0 / 3.0 + 0.0) / 2.0)
    assert s["std"] == pytest.approx(np.sqrt(2.0 / 3.0) / 2.0)
    assert s["std_mc_std"] == pytest.approx(np.sqrt(2.0 / 3.0) / 2.0)
    # the thesis's form: variance is the square of std for one seed
    one = error_stats(e[:1])
    assert one["variance"] == pytest.approx(one["std"] ** 2)


def test_error_stats_without_samples_reports_none() -> None:
    s = error_stats(np.full((2, 4), np.nan))
    assert s["samples"] == 0 and s["mean"] is None and s["std_mc_std"] is None


def test_every_table_is_a_case() -> None:
    assert {c.table for c in CASES} == set(result_tables())
    for c in CASES:
        assert result_tables()[c.table].scenario == c.scenario
        assert result_tables()[c.table].quantity == c.quantity


@pytest.mark.parametrize(
    "argv", [["--seeds", "0"], ["--workers", "0"], ["--shadowing", "per_pixel"]]
)
def test_cli_rejects_bad_arguments(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    out = tmp_path_factory.mktemp("reproduction")
    assert main(["--quick", "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "report.json").read_text())
    return out, doc, (out / "report.md").read_text()


@pytest.mark.slow
def test_quick_run_reports_every_table_next_to_the_thesis(
    quick_report: tuple[Path, dict[str, Any], str],
) -> None:
    _, doc, md = quick_report
    printed = result_tables()
    assert [t["table"] for t in doc["tables"]] == [c.table for c in CASES]
    for t in doc["tables"]:
        for row, stats in printed[t["table"]].rows.items():
            entry = t["rows"][row]
            if stats is None:
                assert entry["thesis"] is None
                continue
            assert entry["thesis"] == {
                "mean": stats.mean,
                "variance": stats.variance,
                "std": stats.std,
            }
            assert entry["reproduction"]["samples"] > 0, (t["table"], row)
            assert entry["better"]["samples"] > 0, (t["table"], row)
        assert f"### Table {t['table']}:" in md
    # the thesis's own number appears verbatim next to the reproduction
    assert "| Odometry | mean | 2.8802 |" in md
    assert "## Differences from the thesis, explained" in md


@pytest.mark.slow
def test_quick_run_counts_failures_and_writes_plots(
    quick_report: tuple[Path, dict[str, Any], str],
) -> None:
    out, doc, md = quick_report
    f = doc["failures"]
    # at the printed indoor pose every camera step is a gated failure
    assert f["indoor_stationary"]["failed"] == {
        "gated_planar_angle": f["indoor_stationary"]["camera_steps"]
    }
    # Table 8.5's run hears fewer than 4 transmitters now and then
    assert f["outdoor_stationary_4"]["lls"]["failed"].get("TOO_FEW_BEACONS", 0) > 0
    assert doc["plots"]
    for name in doc["plots"]:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"]({name})" in md
    par = doc["parameters"]
    assert 2.0 <= par["fit"]["path_loss_exponent"] <= 6.0
    assert all(v > 0 for v in par["outdoor"]["wifi_variance_m2"])
    assert doc["config"]["quick"] is True


@pytest.mark.slow
def test_quick_report_quotes_only_numbers_of_its_document(
    quick_report: tuple[Path, dict[str, Any], str],
) -> None:
    _, doc, md = quick_report
    assert unsourced_numbers(md, doc) == []
    # the check bites: one hard-coded number in the prose is caught, and so are the turn
    # times the report used to hard-code
    differences = md.index("## Differences from the thesis, explained")
    tampered = md[:differences] + "The EKF mean is 1.2345 m. " + md[differences:]
    assert unsourced_numbers(tampered, doc) == ["1.2345"]
    # (a short number may match an unrelated value by chance, so not every one of them is)
    assert unsourced_numbers("the turns fall at 7.6-11.4 s and 16.5-20.3 s", doc)


@pytest.mark.slow
def test_quick_report_lists_every_flagged_cell_with_a_cause(
    quick_report: tuple[Path, dict[str, Any], str],
) -> None:
    _, doc, md = quick_report
    d = doc["discrepancies"]
    labels = {"odometry": "Odometry", "odometry_imu": "Odometry and IMU"}
    n_cells = sum(3 for t in result_tables().values() for r in t.rows.values() if r is not None)
    assert d["cells"] == n_cells
    flagged = [c for c in d["scores"] if c["flagged"]]
    assert len(flagged) == d["flagged"] > 0
    section = md[md.index("## Discrepancies beyond") : md.index("## Heavy tails")]
    for c in flagged:
        assert abs(c["z"]) > d["threshold"]
        assert c["cause"] in ("measured", "partial", "not_measured", "unexplained")
        bullet = f"- **Table {c['table']}, {labels[c['row']]}, {c['statistic']}**:"
        assert bullet in section, bullet
    for c in d["scores"]:
        if c["flagged"] is False:
            assert f"**Table {c['table']}, {labels[c['row']]}, {c['statistic']}**" not in section
    # the prose states the trajectory's turn times and the exact Q
    turns = doc["scenarios"]["outdoor_moving_80"]["turns_s"]
    assert " and ".join(f"{a:.2f}-{b:.2f} s" for a, b in turns) in md
    assert "0.025, 0.025" in md and "0.015 per s" in md
    # the tails of the moving indoor errors are reported
    assert "| listing_b1 | Odometry | position |" in md
