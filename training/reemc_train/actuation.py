"""How a policy's target reaches the servos: the one substep schedule every backend uses.

A target chosen at the start of control period k acts `latency` physics substeps later, so a
latency of up to two control periods (sensor -> target on a real robot: DDS, ros_control,
ros1_bridge) needs a queue of the targets of earlier periods, as a real loop has. The native
backend, the MJX env and the evaluator all call `substep_targets`; `xp` is numpy or jax.numpy.
"""

from __future__ import annotations

import math
from typing import Any


def history_depth(max_latency_substeps: int, substeps: int) -> int:
    """Targets to keep (the newest included) for a latency of up to `max_latency_substeps`."""
    return 1 + math.ceil(max(max_latency_substeps, 0) / substeps)


def push_target(history: Any, target: Any, xp: Any) -> Any:
    """history (..., depth, nu), newest first -> the same with `target` in front."""
    return xp.concatenate([target[..., None, :], history[..., :-1, :]], axis=-2)


def substep_targets(history: Any, latency: Any, substeps: int, xp: Any) -> Any:
    """The target acting at each substep of this period: (..., substeps, nu).

    `history[..., 0, :]` is this period's target, `[..., j, :]` the one of j periods before;
    `latency` (...,) in substeps. At substep s the newest target that has arrived is j periods
    old, j = ceil((latency - s) / substeps), never below 0 nor past the queue.
    """
    depth = history.shape[-2]
    s = xp.arange(substeps)
    lat = xp.asarray(latency)[..., None]
    j = xp.clip((lat - s + substeps - 1) // substeps, 0, depth - 1)  # (..., substeps)
    return xp.take_along_axis(history, j[..., None], axis=-2)
