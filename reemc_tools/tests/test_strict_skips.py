"""launch_scripts/test's rule: a skip fails the run unless it is named as expected (15.5)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from reemc_tools.strict_skips import expected_patterns, unexpected

SKIPPING = """
import pytest

def test_runs():
    pass

def test_needs_a_display():
    pytest.skip("xvfb-run not installed")
"""


PYTEST = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider"]
PYTEST += ["-p", "reemc_tools.strict_skips"]


def _pytest(path: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PYTEST, str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        cwd=path.parent,
        timeout=120,
        check=False,
    )


def test_patterns_and_matching():
    pats = expected_patterns("# comment\n  x\\.py::a: no GL  # why\n\n", "b;; ")
    assert [p.pattern for p in pats] == ["x\\.py::a: no GL", "b"]
    skips = ["x.py::a: no GL here", "y.py::c: other"]
    assert unexpected(skips, pats) == ["y.py::c: other"]


def test_an_unexpected_skip_fails_the_run(tmp_path):
    f = tmp_path / "test_skipping.py"
    f.write_text(SKIPPING)
    r = _pytest(f)
    assert r.returncode == 1, r.stdout
    assert "1 unexpected skip(s)" in r.stdout
    assert "test_needs_a_display: xvfb-run not installed" in r.stdout


def test_an_expected_skip_passes(tmp_path):
    f = tmp_path / "test_skipping.py"
    f.write_text(SKIPPING)
    r = _pytest(f, REEMC_EXPECTED_SKIPS="test_needs_a_display: xvfb-run")
    assert r.returncode == 0, r.stdout
    assert "unexpected" not in r.stdout
