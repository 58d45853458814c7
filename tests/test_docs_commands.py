"""The commands the documentation gives still work.

The README's command table and ``docs/conformance-howto.md``'s "Check before committing" steps
are read from the files themselves, so a command that is renamed, loses an option or points at
a file that moved fails here, not in a new user's terminal. Each command is checked as cheaply
as it can be checked for real:

- ``tox -e NAME``: ``NAME`` is an environment of ``tox.ini``;
- ``.venv/bin/pytest ARGS``: pytest collects at least one test from ``ARGS`` (nothing runs);
- ``.venv/bin/python -m MODULE ARGS`` and ``.venv/bin/python FILE ARGS``: ``--help`` exits 0 and
  lists every ``--option`` the documented command uses;
- ``.venv/bin/ruff`` / ``.venv/bin/mypy`` / ``.venv/bin/lint-imports``: the tool is installed
  and every path it is given exists.

The commands that are cheap and change nothing are also run as written (the fixture check, a
one-capability conformance run and a broken implementation's rejection).
"""

from __future__ import annotations

import configparser
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
HOWTO = ROOT / "docs" / "conformance-howto.md"
#: Placeholders of the how-to, filled with a family that exists.
PLACEHOLDERS = {
    "<cap>": "frames",
    "<family>": "frames",
    "<Class>": "TransposedRotationInCompose",
    "<your files>": "conformance/strategies.py",
}
#: Environment assignments that may precede a command (``OPENBLAS_NUM_THREADS=1 ...``).
ASSIGNMENT = re.compile(r"^[A-Z_][A-Z0-9_]*=\S*$")


def readme_table_commands() -> list[str]:
    """Every backticked command in the command column of the README's table."""
    commands = []
    in_table = False
    for line in README.read_text().splitlines():
        if line.startswith("| what | command |"):
            in_table = True
            continue
        if in_table and not line.startswith("|"):
            break
        if in_table and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            commands += re.findall(r"`([^`]+)`", cells[-1])
    return commands


def howto_check_commands() -> list[str]:
    """The lines of the how-to's "Check before committing" block, placeholders filled."""
    text = HOWTO.read_text()
    section = text[text.index("## Check before committing") :]
    block = section.split("```")[1]
    commands = []
    for line in block.strip().splitlines():
        line = line.split("  #")[0].strip()
        for part in line.split(";"):
            part = part.strip()
            for placeholder, value in PLACEHOLDERS.items():
                part = part.replace(placeholder, value)
            if part:
                commands.append(part)
    return commands


def tox_environments() -> set[str]:
    config = configparser.ConfigParser()
    config.read(ROOT / "tox.ini")
    named = {s.split(":", 1)[1] for s in config.sections() if s.startswith("testenv:")}
    listed = {e.strip() for e in config["tox"]["env_list"].split(",")}
    return named | listed


def _words(command: str) -> list[str]:
    words = shlex.split(command)
    while words and ASSIGNMENT.match(words[0]):
        words.pop(0)
    return words


def _run(argv: list[str], timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        argv, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
    )


def _options(words: list[str]) -> list[str]:
    return [w.split("=")[0] for w in words if w.startswith("--")]


def check_command(command: str) -> None:
    """Fail unless ``command`` still works (see the module docstring for how each is checked)."""
    words = _words(command)
    assert words, f"empty command {command!r}"
    program, args = words[0], words[1:]
    if program == "tox":
        assert args[:1] == ["-e"], f"{command!r}: only `tox -e NAME` is documented"
        assert args[1] in tox_environments(), f"{command!r}: no tox environment {args[1]!r}"
    elif program == ".venv/bin/pytest":
        # pytest exits 5 when it collects no test, 4 on a bad option or path
        out = _run([sys.executable, "-m", "pytest", "--collect-only", *args])
        assert out.returncode == 0, f"{command!r} collects nothing:\n{out.stdout[-2000:]}"
    elif program == ".venv/bin/python":
        target = args[:2] if args[0] == "-m" else args[:1]
        if args[0] != "-m":
            assert (ROOT / args[0]).is_file(), f"{command!r}: no file {args[0]}"
        out = _run([sys.executable, *target, "--help"], timeout=120)
        assert out.returncode == 0, f"{command!r}: --help fails:\n{out.stderr[-2000:]}"
        for option in _options(args):
            assert option in out.stdout, f"{command!r}: --help does not list {option}"
    elif program in (".venv/bin/ruff", ".venv/bin/mypy", ".venv/bin/lint-imports"):
        tool = Path(sys.executable).with_name(Path(program).name)
        assert tool.exists(), f"{command!r}: {tool} is not installed"
        subcommands = {"check", "format"}
        for path in (a for a in args if not a.startswith("-") and a not in subcommands):
            assert (ROOT / path).exists(), f"{command!r}: no path {path}"
    elif program.startswith("bin/"):
        assert (ROOT / program).is_file(), f"{command!r}: no script {program}"
    else:
        raise AssertionError(f"{command!r}: the docs check does not know how to check {program}")


def test_the_readme_table_has_its_commands() -> None:
    commands = readme_table_commands()
    assert len(commands) >= 10, commands
    assert any(c.startswith("tox -e") for c in commands)


@pytest.mark.parametrize("command", readme_table_commands())
def test_readme_command_works(command: str) -> None:
    check_command(command)


@pytest.mark.parametrize("command", howto_check_commands())
def test_howto_check_step_works(command: str) -> None:
    check_command(command)


def test_a_missing_option_is_caught() -> None:
    # The check itself must be able to fail: an option no --help lists, a file that is gone.
    with pytest.raises(AssertionError, match="does not list --no-such-option"):
        check_command(".venv/bin/python -m agvloc.fixtures.manifest check --no-such-option")
    with pytest.raises(AssertionError, match="no tox environment"):
        check_command("tox -e no-such-env")
    with pytest.raises(AssertionError, match="collects nothing"):
        check_command(".venv/bin/pytest benchmarks/no_such_file.py")


def test_fixture_check_runs_as_documented() -> None:
    out = _run([sys.executable, "-m", "agvloc.fixtures.manifest", "check"])
    assert out.returncode == 0, out.stdout + out.stderr


def test_howto_conformance_steps_run_as_documented(tmp_path: Path) -> None:
    """The how-to's first two steps for real: the reference passes, a broken one is rejected."""
    cap = PLACEHOLDERS["<cap>"]
    report = str(tmp_path / "report.json")
    ok = _run([sys.executable, "-m", "agvloc.conformance", "--capability", cap, "--report", report])
    assert ok.returncode == 0, ok.stdout[-2000:]
    broken = f"agvloc.conformance.broken.{PLACEHOLDERS['<family>']}:{PLACEHOLDERS['<Class>']}"
    bad = _run(
        [
            sys.executable,
            "-m",
            "agvloc.conformance",
            "--impl",
            broken,
            "--capability",
            cap,
            "--report",
            report,
        ]
    )
    assert bad.returncode == 1, bad.stdout[-2000:]
    assert "not conformant" in bad.stdout
