"""The Makefile's `make report` as `make -n` prints it: where a SET= sweep goes, what the last line
says, and pip kept quiet. Nothing is run (``-n``), but ``$(shell ...)`` (SET's hash)."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="GNU make is not installed")


def dry_run(*args: str) -> list[str]:
    done = subprocess.run(["make", "-n", "--no-print-directory", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    # join the recipe's continued lines
    return done.stdout.replace("\\\n", " ").splitlines()


def _command(lines: list[str], word: str) -> str:
    found = [line for line in lines if f"-m cvcts_eval {word} " in line]
    assert len(found) == 1, lines
    return found[0]


def _out(command: str) -> str:
    return re.search(r"--out (\S+)", command).group(1)


def test_plain_report_sweeps_the_quick_grid_and_says_what_to_open():
    lines = dry_run("report")
    sweep = _command(lines, "sweep")
    assert "--grid quick --quick" in sweep and _out(sweep) == "reports/sweeps/dragon_plane/quick"
    report = _command(lines, "report")
    assert report.split("--out")[0].split()[-1] == "reports/sweeps/dragon_plane/quick"
    assert _out(report) == "reports/dragon_plane"
    last = lines[-1]
    assert last.startswith('echo "Done: open reports/dragon_plane/index.html')
    assert f"file://{ROOT}/reports/dragon_plane/index.html" in last


def test_set_overrides_go_to_a_sweep_and_report_of_their_own():
    plain = _out(_command(dry_run("report"), "sweep"))
    outs = {}
    for value in ("--set render.width=256", "--set render.width=128",
                  "--set 'objects.0.color=[1, 0, 0]'"):
        lines = dry_run("report", f"SET={value}")
        sweep, report = _command(lines, "sweep"), _command(lines, "report")
        tag = hashlib.sha256(value.encode()).hexdigest()[:8]
        assert _out(sweep) == f"{plain}-set-{tag}"
        assert value in sweep
        assert report.split("--out")[0].split()[-1] == _out(sweep)   # only its own records
        assert _out(report) == f"reports/dragon_plane-set-{tag}"
        assert f"open reports/dragon_plane-set-{tag}/index.html" in lines[-1]
        outs[value] = _out(sweep)
    assert len(set(outs.values())) == len(outs)


def test_full_report_with_set_keeps_every_grid_apart():
    lines = dry_run("report", "FULL=1", "SET=--set render.width=256")
    tag = hashlib.sha256(b"--set render.width=256").hexdigest()[:8]
    report = _command(lines, "report")
    sweeps = report.split("--out")[0].split()[4:]
    assert sweeps and all(s.endswith(f"-set-{tag}") for s in sweeps), sweeps


def test_pip_is_quiet():
    lines = dry_run("-B", ".venv/.installed-stamp")
    pip = [line for line in lines if " -m pip install" in line]
    assert len(pip) == 2, lines
    for line in pip:
        assert "PIP_ROOT_USER_ACTION=ignore" in line
        assert " -qq " in line and "--disable-pip-version-check" in line
