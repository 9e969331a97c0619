"""The nominal evaluation: a command grid, standing, pushes, with DR off and on."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

from reemc_train.evaluate.criteria import PUSH_N, PUSH_S, grid_pass
from reemc_train.evaluate.judged import judged
from reemc_train.evaluate.metrics import SETTLE_S, summarize
from reemc_train.evaluate.report import filmstrip, plot_contact_schedule, plot_tracking
from reemc_train.evaluate.rollout import Evaluator, Push, Trace

GRID_VX = (-0.3, 0.0, 0.5, 1.0)


GRID_VY = (-0.3, 0.0, 0.3)


GRID_YAW = (-0.5, 0.0, 0.5)


def push_trials(ev: Evaluator, dr: bool, quick: bool) -> dict[str, Any]:
    """50 N for 0.2 s, lateral, while walking at 0.5 m/s: both sides at each of 10 points of
    the 1 s gait cycle (onsets 5.0 ... 5.9 s), 4 s and more after the push to show a fall."""
    trials = []
    phases = (0, 3, 6) if quick else range(10)
    for i in phases:
        for side in (1.0, -1.0):
            start = 5.0 + 0.1 * i
            tr = ev.run(
                (0.5, 0.0, 0.0),
                10.0,
                dr=dr,
                seed=100 + 2 * i + (side < 0),
                pushes=(Push(start, PUSH_S, (0.0, PUSH_N * side)),),
            )
            trials.append(
                {
                    "start_s": start,
                    "force_y_heading_frame": PUSH_N * side,
                    "fell": tr.fell,
                    "fall_reasons": tr.fall_reasons,
                }
            )
    return {"trials": trials, "survival_share": sum(not t["fell"] for t in trials) / len(trials)}


def evaluate(
    policy_dir: Path,
    out: Path,
    quick: bool = False,
    pictures: bool = True,
    ev: Evaluator | None = None,
) -> dict:
    ev = ev or Evaluator(policy_dir)
    out.mkdir(parents=True, exist_ok=True)
    grid = list(itertools.product(GRID_VX, GRID_VY, GRID_YAW))
    if quick:
        grid = [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.5, 0.0, 0.5)]
    report: dict[str, Any] = {**judged(policy_dir, ev), "settle_s": SETTLE_S, "duration_s": 20.0}
    traces: dict[str, Trace] = {}
    for dr in (False, True):
        key = "dr_on" if dr else "dr_off"
        rows = []
        for i, c in enumerate(grid):
            tr = ev.run(c, 20.0, dr=dr, seed=i)
            s = summarize(tr)
            rows.append(s)
            if not dr:
                traces[str(c)] = tr
        n = len(rows)
        report[key] = {
            "grid": rows,
            "no_fall_share": sum(not r["fell"] for r in rows) / n,
            "tracking_pass_share": sum(grid_pass(r) for r in rows) / n,
            "forward_1ms": next((r for r in rows if r["command"] == [1.0, 0.0, 0.0]), None),
            "standing": next((r for r in rows if r["command"] == [0.0, 0.0, 0.0]), None),
            "push_50N_0.2s": push_trials(ev, dr, quick),
        }
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    if pictures:
        plot_tracking(report, traces, out)
        plot_contact_schedule(
            traces.get(str((1.0, 0.0, 0.0))) or next(iter(traces.values())),
            out / "contact_schedule.png",
        )
        filmstrip(ev, out / "filmstrip.png")
    return report
