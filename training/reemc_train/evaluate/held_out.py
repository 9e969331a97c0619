"""Judged on draws nothing chose with (issue 33).

- `held_out`: N random points of the robustness box, every axis uniform over its range and
  each joint's encoder offset drawn on its own, each with a random command, seeded when the
  evaluation runs (the seed is printed and recorded). The fixed sweep (`box_sweep`) chose
  among A/B arms and checkpoints; this draw never does, so it is the out-of-sample figure.
- `contact_grid`: 63 commands (vx -0.3 ... 1.0 in 7 steps x vy -0.3/0/0.3 x yaw -0.5/0/0.5,
  12 s each, DR off): which runs touched a leg with the other, how close the legs came, and
  how far the soles were apart sideways at the least.
"""

from __future__ import annotations

import dataclasses
import itertools
import secrets
from collections.abc import Sequence
from typing import Any

import numpy as np
from sim_bridge import box
from sim_bridge.scenario import CommandRanges
from sim_bridge.variant import Variant

from reemc_train.evaluate.batch import Episode, run_batch
from reemc_train.evaluate.rollout import Evaluator

HELD_OUT_S = 12.0
CONTACT_GRID_VX = tuple(float(x) for x in np.round(np.linspace(-0.3, 1.0, 7), 4))
CONTACT_GRID_VY = (-0.3, 0.0, 0.3)
CONTACT_GRID_YAW = (-0.5, 0.0, 0.5)
CONTACT_GRID_S = 12.0


def fresh_seed() -> int:
    """A seed nobody chose: drawn from the OS when the evaluation runs."""
    return secrets.randbelow(2**31)


def draw_points(
    n: int, seed: int, ranges: CommandRanges, joints: Sequence[str]
) -> list[dict[str, Any]]:
    """N points of the box: each axis uniform over [lo, hi]; the encoder offset per joint
    (uniform within the axis's range, each joint its own); a command uniform over the
    contract's ranges."""
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(n):
        axes = {a.name: float(rng.uniform(a.lo, a.hi)) for a in box.AXES}
        enc = box.AXIS["encoder_offset_rad"]
        offsets = {j: float(rng.uniform(enc.lo, enc.hi)) for j in joints}
        cmd = tuple(
            float(rng.uniform(lo, hi)) for lo, hi in zip(ranges.lower, ranges.upper, strict=True)
        )
        pts.append({"axes": axes, "encoder_offsets": offsets, "command": cmd})
    return pts


def point_variant(ev: Evaluator, i: int, pt: dict[str, Any]) -> Variant:
    axes = {k: v for k, v in pt["axes"].items() if k != "encoder_offset_rad"}
    v = Variant.from_box(name=f"held_out{i}", model_mass=ev.robot.mass, **axes)
    return dataclasses.replace(v, encoder_offsets=tuple(sorted(pt["encoder_offsets"].items())))


def held_out(ev: Evaluator, n: int, seed: int | None = None) -> dict[str, Any]:
    """The held-out draw: rows and totals (falls, runs that touched themselves)."""
    seed = fresh_seed() if seed is None else seed
    ranges = CommandRanges.from_contract(ev.policy.meta)
    pts = draw_points(n, seed, ranges, ev.robot.joint_names)
    eps = [
        Episode(point_variant(ev, i, p), tuple(p["command"]), seed=i, label=f"held_out|{i}|")
        for i, p in enumerate(pts)
    ]
    rows = []
    for p, o in zip(pts, run_batch(ev, eps, HELD_OUT_S), strict=True):
        rows.append({**o.summary(), "point": p})
    return {"seed": seed, "n": n, "episode_s": HELD_OUT_S, **totals(rows), "rows": rows}


def contact_grid(ev: Evaluator) -> dict[str, Any]:
    """The 63-command self-contact check, DR off."""
    cmds = list(itertools.product(CONTACT_GRID_VX, CONTACT_GRID_VY, CONTACT_GRID_YAW))
    eps = [Episode(Variant(), c, label=f"grid|{i}|") for i, c in enumerate(cmds)]
    rows = [o.summary() for o in run_batch(ev, eps, CONTACT_GRID_S)]
    return {"episode_s": CONTACT_GRID_S, **totals(rows), "rows": rows}


def totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Falls and self-contact over rows that carry `metrics.self_contact`'s fields."""
    touched = [r for r in rows if r.get("touched_itself")]
    return {
        "runs": len(rows),
        "falls": sum(bool(r["fell"]) for r in rows),
        "runs_touched_itself": len(touched),
        "runs_leg_contact": sum(r.get("leg_contact_ticks", 0) > 0 for r in rows),
        "runs_feet_crossed": sum(bool(r.get("feet_crossed")) for r in rows),
        "min_leg_distance_m": min((r["min_leg_distance_m"] for r in rows), default=None),
        "min_sole_lateral_m": min((r["min_sole_lateral_m"] for r in rows), default=None),
        "worst_overlap_runs": [
            {"command": r["command"], "min_leg_distance_m": r["min_leg_distance_m"]}
            for r in sorted(rows, key=lambda r: r["min_leg_distance_m"])[:5]
        ],
    }
