"""The conformance report: a table per capability and equation, and its JSON form.

The verdict is ``conformant`` when every claimed capability ran with no
failure (known failures listed in the known-failures file excepted, and
reported) and a program under test broke no rule of the protocol,
``not conformant`` otherwise.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Report", "report_path_problem", "write_report"]

_COLUMNS = ("passed", "failed", "skipped", "xfailed", "xpassed")


@dataclass
class Report:
    harness: dict[str, Any] = field(default_factory=dict)
    implementation: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] = field(default_factory=dict)
    table: dict[str, dict[str, dict[str, int]]] = field(default_factory=dict)
    cases: list[dict[str, str]] = field(default_factory=list)
    known_failures_unmatched: list[str] = field(default_factory=list)
    # Output of a program that belongs to an earlier request (request, op, case, message).
    protocol_violations: list[dict[str, Any]] = field(default_factory=list)

    def add(self, cid: str, capability: str, equation: str, outcome: str, message: str) -> None:
        self.cases.append(
            {
                "id": cid,
                "capability": capability,
                "equation": equation,
                "outcome": outcome,
                "message": message,
            }
        )

    @property
    def totals(self) -> dict[str, int]:
        totals = dict.fromkeys(_COLUMNS, 0)
        for eqs in self.table.values():
            for counts in eqs.values():
                for k in _COLUMNS:
                    totals[k] += counts.get(k, 0)
        return totals

    @property
    def failures(self) -> list[dict[str, str]]:
        return [c for c in self.cases if c["outcome"] in ("failed", "xpassed")]

    @property
    def verdict(self) -> str:
        totals = self.totals
        if "load_error" in self.implementation:
            return "not conformant (implementation could not be loaded)"
        if totals["failed"] or totals["xpassed"] or self.protocol_violations:
            return "not conformant"
        if totals["xfailed"]:
            return "partially conformant (known failures)"
        return "conformant" if totals["passed"] else "nothing tested"

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": "agvloc-conformance-report",
            "schemaVersion": "1.0",
            "harness": self.harness,
            "implementation": self.implementation,
            "environment": self.environment,
            "verdict": self.verdict,
            "totals": self.totals,
            "capabilities": self.table,
            "failures": self.failures,
            "known_failures_unmatched": self.known_failures_unmatched,
            "protocol_violations": self.protocol_violations,
            "cases": self.cases,
        }

    def render_text(self) -> list[str]:
        impl = self.implementation
        lines = [
            "",
            "=" * 80,
            f"agvloc conformance report  (harness {self.harness.get('version')}, "
            f"protocol {self.harness.get('protocol_version')})",
            f"implementation: {impl.get('name')} {impl.get('version', '')} "
            f"[{impl.get('kind', '?')}: {impl.get('spec', '')}]",
            f"claims: {', '.join(impl.get('capabilities', [])) or '-'}",
            f"hypothesis profile: {self.environment.get('hypothesis_profile')}",
        ]
        if "protocol_version" in impl:
            lines.append(f"protocol spoken by the implementation: {impl['protocol_version']}")
        if "load_error" in impl:
            lines.append(f"load error: {impl['load_error']}")
        lines += [
            "-" * 80,
            f"{'capability':<20}{'equation':<20}" + "".join(f"{c:>8}" for c in _COLUMNS),
        ]
        claimed = set(impl.get("capabilities", []))
        for cap, eqs in self.table.items():
            note = "" if cap in claimed else " (unclaimed)"
            for i, (eq, counts) in enumerate(sorted(eqs.items())):
                label = (cap + note) if i == 0 else ""
                lines.append(
                    f"{label[:19]:<20}{eq[:19]:<20}"
                    + "".join(f"{counts.get(c, 0):>8}" for c in _COLUMNS)
                )
        totals = self.totals
        lines.append("-" * 80)
        lines.append(f"{'total':<40}" + "".join(f"{totals[c]:>8}" for c in _COLUMNS))
        failures = self.failures
        if failures:
            lines.append("failures:")
            for f in failures[:40]:
                lines.append(f"  {f['id']} (eq {f['equation']}): {f['message'][:160]}")
            if len(failures) > 40:
                lines.append(f"  ... and {len(failures) - 40} more (see the JSON report)")
        if self.protocol_violations:
            lines.append("protocol violations (output belonging to an earlier request):")
            for v in self.protocol_violations[:10]:
                lines.append(
                    f"  request {v['request']} ({v['op']}, case {v.get('case') or '-'}): "
                    f"{v['message'][:160]}"
                )
        if self.known_failures_unmatched:
            lines.append(
                "known-failures entries matching no test: "
                + ", ".join(self.known_failures_unmatched)
            )
        lines.append(f"verdict: {self.verdict}")
        lines.append("=" * 80)
        return lines


def report_path_problem(path: Path) -> str | None:
    """Why the report cannot be written at ``path`` (None: it can), checked before a run.

    Creates missing parent folders, as :func:`write_report` does; leaves no file behind.
    """
    if path.is_dir():
        return "is a directory"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        existed = path.exists()
        with path.open("a"):
            pass
        if not existed:
            path.unlink()
    except OSError as exc:
        return f"cannot be written: {exc.strerror or exc}"
    return None


def write_report(report: Report, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_json(), indent=2) + "\n")
