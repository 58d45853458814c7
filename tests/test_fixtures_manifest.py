"""The committed fixtures tree matches ``fixtures/manifest.json``; the manifest tool
detects missing, extra and changed files (shown on temporary copies)."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agvloc import fixtures
from agvloc.fixtures import manifest
from agvloc.fixtures.manifest import ManifestError


def test_committed_tree_matches_manifest() -> None:
    report = manifest.verify()
    assert report.ok, str(report)
    assert report.checked >= 7  # at least the seven thesis files


def test_manifest_is_canonical_and_lists_the_thesis_files() -> None:
    path = fixtures.ROOT / manifest.MANIFEST_NAME
    text = path.read_text(encoding="utf-8")
    data = json.loads(text)
    assert text == json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    assert data["schema"] == manifest.SCHEMA and data["algorithm"] == "sha256"
    for name in (
        "cameras",
        "marker_map",
        "results",
        "scenarios",
        "sensors",
        "transmitters",
        "vehicle",
    ):
        assert f"thesis/{name}.json" in data["files"]
    assert not any(k.endswith(".py") or "__pycache__" in k for k in data["files"])


def test_hash_agrees_with_hashlib_and_sha256sum() -> None:
    target = fixtures.ROOT / "thesis" / "cameras.json"
    expected = hashlib.sha256(target.read_bytes()).hexdigest()
    assert manifest.sha256_file(target) == expected
    listed = json.loads((fixtures.ROOT / "manifest.json").read_text())["files"]
    assert listed["thesis/cameras.json"] == {"sha256": expected, "size": target.stat().st_size}
    tool = shutil.which("sha256sum")
    if tool is not None:
        out = subprocess.run([tool, str(target)], capture_output=True, text=True, check=True)
        assert out.stdout.split()[0] == expected


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A temporary fixtures tree (a copy of the thesis files plus a few vectors) with
    its manifest freshly written. Only ``thesis/`` is copied: the golden set may be large."""
    root = tmp_path / "fixtures"
    shutil.copytree(fixtures.ROOT / "thesis", root / "thesis")
    (root / "vectors").mkdir()
    (root / "vectors" / "a.jsonl").write_text('{"x": 1}\n', encoding="utf-8")
    (root / "vectors" / "gen.py").write_text("# generator, not data\n", encoding="utf-8")
    (root / "vectors" / "__pycache__").mkdir()
    (root / "vectors" / "__pycache__" / "gen.cpython-311.pyc").write_bytes(b"\0")
    manifest.write_manifests(root)
    assert manifest.verify(root=root).ok
    return root


def test_changed_file_is_detected(tree: Path) -> None:
    target = tree / "thesis" / "marker_map.json"
    data = target.read_bytes()
    target.write_bytes(data.replace(b"100.2", b"100.3", 1))  # same size, different bytes
    report = manifest.verify(root=tree)
    assert not report.ok
    assert report.changed == ["thesis/marker_map.json"]
    assert report.missing == [] and report.extra == []


def test_missing_and_extra_files_are_detected(tree: Path) -> None:
    (tree / "thesis" / "results.json").unlink()
    (tree / "vectors" / "new.jsonl").write_text("{}\n", encoding="utf-8")
    report = manifest.verify(root=tree)
    assert report.missing == ["thesis/results.json"]
    assert report.extra == ["vectors/new.jsonl"]
    text = str(report)
    assert "missing: thesis/results.json" in text and "extra: vectors/new.jsonl" in text


def test_python_files_caches_and_hidden_files_are_not_data(tree: Path) -> None:
    listed = json.loads((tree / "manifest.json").read_text())["files"]
    assert "vectors/a.jsonl" in listed
    assert not any(k.endswith((".py", ".pyc")) for k in listed)
    (tree / ".hidden").write_text("x", encoding="utf-8")
    (tree / "vectors" / "other.py").write_text("x = 1\n", encoding="utf-8")
    assert manifest.verify(root=tree).ok


def test_update_is_deterministic(tree: Path) -> None:
    first = (tree / "manifest.json").read_bytes()
    manifest.write_manifests(tree)
    assert (tree / "manifest.json").read_bytes() == first


def test_sub_manifest_is_covered_by_one_check(tree: Path) -> None:
    golden = tree / "golden"
    golden.mkdir()
    for i in range(30):
        (golden / f"img_{i:03d}.png").write_bytes(bytes([i]) * (100 + i))
    manifest.write_manifests(tree, split=["golden"])
    root_listing = json.loads((tree / "manifest.json").read_text())["files"]
    assert "golden/manifest.json" in root_listing
    assert not any(k.startswith("golden/img_") for k in root_listing)
    sub = json.loads((golden / "manifest.json").read_text())["files"]
    assert len(sub) == 30 and "img_007.png" in sub
    assert manifest.verify(root=tree).ok
    # A change deep in the golden set shows up in the single top-level check...
    (golden / "img_007.png").write_bytes(b"changed")
    report = manifest.verify(root=tree)
    assert report.changed == ["golden/img_007.png"]
    # ...and so does a hand-edited sub-manifest (its own hash is in the root).
    manifest.write_manifests(tree)
    assert manifest.verify(root=tree).ok
    (golden / "manifest.json").write_text(
        (golden / "manifest.json").read_text().replace('"size": 100', '"size": 101'),
        encoding="utf-8",
    )
    report = manifest.verify(root=tree)
    assert "golden/manifest.json" in report.changed
    assert "golden/img_000.png" in report.changed


def test_verify_selected_paths(tree: Path) -> None:
    assert manifest.verify(["thesis/cameras.json"], root=tree).ok
    assert manifest.verify([tree / "thesis" / "cameras.json"], root=tree).ok
    (tree / "thesis" / "cameras.json").write_text("{}", encoding="utf-8")
    report = manifest.verify(["thesis/cameras.json", "vectors/a.jsonl"], root=tree)
    assert report.changed == ["thesis/cameras.json"] and report.checked == 2
    unlisted = manifest.verify(["vectors/none.jsonl"], root=tree)
    assert unlisted.extra == ["vectors/none.jsonl"]
    with pytest.raises(ManifestError):
        manifest.verify(["../outside.json"], root=tree)
    with pytest.raises(ManifestError, match="mismatches"):
        report.raise_if_failed()


def test_foreign_manifest_is_an_error(tree: Path) -> None:
    (tree / "manifest.json").write_text('{"schema": "something else"}', encoding="utf-8")
    report = manifest.verify(root=tree)
    assert report.errors and not report.ok


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "agvloc.fixtures.manifest", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(fixtures.ROOT).parent,
    )


def test_command_line_check_exit_status(tree: Path) -> None:
    ok = _cli("--root", str(tree), "check")
    assert ok.returncode == 0, ok.stderr
    (tree / "thesis" / "sensors.json").write_text("{}", encoding="utf-8")
    (tree / "vectors" / "a.jsonl").unlink()
    bad = _cli("--root", str(tree), "check")
    assert bad.returncode == 1
    assert "changed: thesis/sensors.json" in bad.stderr
    assert "missing: vectors/a.jsonl" in bad.stderr
    assert _cli("--root", str(tree), "update").returncode == 0
    assert _cli("--root", str(tree), "check").returncode == 0


def test_fixtures_path_resolver() -> None:
    p = fixtures.path("thesis/marker_map.json", verify=True)
    assert p == fixtures.ROOT / "thesis" / "marker_map.json"
    with pytest.raises(FileNotFoundError, match=r"nope\.json"):
        fixtures.path("thesis/nope.json")
    with pytest.raises(ValueError):
        fixtures.path("../pyproject.toml")
