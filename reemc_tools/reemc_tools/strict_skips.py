"""pytest plugin: a skipped test fails the run unless it is named as expected (issue 15.5).

`launch_scripts/test` loads it (`-p reemc_tools.strict_skips`). A fresh machine that lacks
something a test needs must not report green by skipping it. Expected skips are regular
expressions matched against "nodeid: reason", one per line in `launch_scripts/expected_skips.txt`
(`#` comments), plus `REEMC_EXPECTED_SKIPS` (the same, separated by `;;`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

#: repository root (reemc_tools/reemc_tools/strict_skips.py -> repo)
EXPECTED_FILE = Path(__file__).resolve().parents[2] / "launch_scripts" / "expected_skips.txt"


def expected_patterns(text: str, env: str = "") -> list[re.Pattern[str]]:
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines += [x.strip() for x in env.split(";;")]
    return [re.compile(x) for x in lines if x]


def unexpected(skips: list[str], patterns: list[re.Pattern[str]]) -> list[str]:
    """The skips ("nodeid: reason") that no pattern names."""
    return [s for s in skips if not any(p.search(s) for p in patterns)]


def _reason(report: pytest.TestReport) -> str:
    lr = report.longrepr
    if isinstance(lr, tuple) and len(lr) == 3:
        return str(lr[2]).removeprefix("Skipped: ")
    return str(lr)


class StrictSkips:
    def __init__(self) -> None:
        text = EXPECTED_FILE.read_text() if EXPECTED_FILE.exists() else ""
        self.patterns = expected_patterns(text, os.environ.get("REEMC_EXPECTED_SKIPS", ""))
        self.skips: list[str] = []

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if report.skipped and not hasattr(report, "wasxfail"):
            self.skips.append(f"{report.nodeid}: {_reason(report)}")

    def pytest_collectreport(self, report: pytest.CollectReport) -> None:
        if report.skipped:  # a whole module skipped (importorskip at module level)
            self.skips.append(f"{report.nodeid}: {_reason(report)}")  # type: ignore[arg-type]

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        bad = unexpected(self.skips, self.patterns)
        if not bad:
            return
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        lines = [f"{len(bad)} unexpected skip(s) count as failures (strict_skips):", *bad]
        lines.append(f"name a skip as expected in {EXPECTED_FILE} if it is meant to happen")
        if tr is not None:
            tr.write_sep("=", "unexpected skips", red=True)
            for ln in lines:
                tr.write_line(ln)
        else:
            print("\n".join(lines))
        if session.exitstatus == 0:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(StrictSkips(), "reemc_strict_skips")
