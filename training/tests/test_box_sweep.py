"""The robustness box's sweep: its design (corners, axis points) and the batch path that runs it,
checked against the single-episode evaluator."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from sim_bridge import box
from sim_bridge.variant import Variant

from reemc_train.evaluate import box_sweep
from reemc_train.evaluate.batch import Episode, run_batch
from reemc_train.evaluate.metrics import summarize
from reemc_train.evaluate.rollout import Evaluator, Push

REPO = Path(__file__).resolve().parents[2]


def test_half_corners_are_an_orthogonal_array() -> None:
    corners = box_sweep.half_corners()
    assert len(corners) == 16
    # +1: half-way toward hi, -1: toward lo (an axis whose nominal is an end, as latency 0
    # or effort blend 1, has the nominal as that half-way point)
    signs = np.array([[1 if c[a.name] == a.half()[1] else -1 for a in box.AXES] for c in corners])
    # every axis at each side half the time, every pair of axes in all four combinations
    assert np.all(signs.sum(axis=0) == 0)
    for i, j in itertools.combinations(range(len(box.AXES)), 2):
        assert (signs[:, i] * signs[:, j]).sum() == 0
    for c in corners:
        for a in box.AXES:
            assert c[a.name] in a.half()


def test_axis_points_reach_both_extremes_of_every_axis() -> None:
    pts = box_sweep.axis_points()
    for a in box.AXES:
        vals = [v for n, v in pts if n == a.name]
        assert a.nominal not in vals  # the nominal runs are shared by every axis
        assert min([*vals, a.nominal]) == a.lo and max([*vals, a.nominal]) == a.hi


def test_batch_agrees_with_the_single_episode_evaluator() -> None:
    """Falls, fall time and tracking of the batch path equal the single path's (the physics
    is the same; only MuJoCo's warm start differs between rollout calls)."""
    ev = Evaluator(REPO / "weights" / "reemc_walk_v1")
    eps = [
        Episode(Variant(), (0.5, 0.0, 0.0)),
        Episode(Variant.from_box(latency_periods=1.0), (0.5, 0.0, 0.5)),
        Episode(Variant(), (0.5, 0.0, 0.0), (Push(1.0, 0.2, (0.0, 150.0)),)),
    ]
    for e, o in zip(eps, run_batch(ev, eps, 3.0), strict=True):
        s = summarize(ev.run(e.command, 3.0, variant=e.variant, pushes=e.pushes))
        b = o.summary()
        assert b["fell"] == s["fell"]
        for k in ("err_vx", "err_vy", "err_yaw", "mean_vx"):
            assert b[k] == pytest.approx(s[k], abs=2e-3), k


def test_a_robot_standing_first_starts_the_policy_later() -> None:
    ev = Evaluator(REPO / "weights" / "reemc_walk_v1")
    (o,) = run_batch(ev, [Episode(Variant(), (0.5, 0.0, 0.0))], 3.0, stand_s=1.0)
    moved_early = np.abs(o.vel[o.t <= 1.0, 0]).max()
    assert moved_early < 0.1 and not o.fell  # holding the default pose: no walking yet
    assert o.vel[o.t > 2.5, 0].mean() > 0.3  # then the policy walks
    assert o.walk_start_s == 1.0


def test_fall_labels_name_the_variant_and_the_command() -> None:
    """A reader must be able to find a fall again: a list of `axis|kp_scale|0.6` four times
    said which variant but not which of its commands."""
    rows = [
        {"group": "axis", "axis": "kp_scale", "value": "0.6", "variant": "kp_scale=0.6",
         "command": [1.0, 0.0, 0.0], "fell": True},
        {"group": "axis", "axis": "kp_scale", "value": "0.6", "variant": "kp_scale=0.6",
         "command": [-0.3, 0.2, 0.0], "fell": True},
        {"group": "corner", "axis": "3", "value": "", "variant": "corner3",
         "command": [0.5, 0.3, -0.5], "fell": False},
        {"group": "random", "axis": "8", "value": "", "variant": "nominal",
         "command": [0.1, 0.2, 0.3], "fell": True},
        {"group": "push", "axis": "90", "value": "200", "variant": "nominal",
         "command": [0.5, 0.0, 0.0], "fell": True},
    ]  # fmt: skip
    rep = {"rows": rows}
    assert box_sweep.fallen(rep) == [
        "kp_scale=0.6 at (+1.0, +0.0, +0.0)",
        "kp_scale=0.6 at (-0.3, +0.2, +0.0)",
    ]
    assert box_sweep.fallen(rep, ("random", "push")) == [
        "random sequence 8",
        "push from 90 deg, 200 N",
    ]
