"""Evaluate an exported policy in plain MuJoCo (not MJX), from the exported files and the MJCF.

    reemc-eval weights/reemc_walk_v2                  # full report into weights/reemc_walk_v2/eval/
    reemc-eval weights/reemc_walk_v2 --quick          # a few commands, no pictures
    reemc-eval weights/reemc_walk_v2 --box            # the robustness box's sweeps too

The package, by concern: `rollout` (one episode: `Evaluator.run`, a robot variant optional),
`metrics` (what an episode measured), `criteria` (the targets as a table), `suite` (the nominal
grid, standing and pushes, DR off and on), `box_sweep` (the robustness box and scenarios),
`report` (plots, filmstrip, READMEs) and `cli`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; must precede importing mujoco

# the names callers and tests use, from where each lives
from reemc_train.evaluate.cli import main as main  # noqa: E402
from reemc_train.evaluate.criteria import CRITERIA as CRITERIA  # noqa: E402
from reemc_train.evaluate.criteria import grid_pass as grid_pass  # noqa: E402
from reemc_train.evaluate.criteria import release_verdicts as release_verdicts  # noqa: E402
from reemc_train.evaluate.criteria import verdicts as verdicts  # noqa: E402
from reemc_train.evaluate.metrics import SETTLE_S as SETTLE_S  # noqa: E402
from reemc_train.evaluate.metrics import summarize as summarize  # noqa: E402
from reemc_train.evaluate.report import SUMMARY_END as SUMMARY_END  # noqa: E402
from reemc_train.evaluate.report import SUMMARY_START as SUMMARY_START  # noqa: E402
from reemc_train.evaluate.report import write_summary_into as write_summary_into  # noqa: E402
from reemc_train.evaluate.rollout import Evaluator as Evaluator  # noqa: E402
from reemc_train.evaluate.rollout import Push as Push  # noqa: E402
from reemc_train.evaluate.rollout import Trace as Trace  # noqa: E402
from reemc_train.evaluate.suite import evaluate as evaluate  # noqa: E402
