"""The soak's 2-minute version (issue 15): bench/soak.py in real time inside `unshare -n`.

policy_node (the trained policy) and sim_bridge over DDS with a random joystick, pushes and
sensor dropouts of 2-3 ticks. At most one fall (v1's, below), RSS of both flat after the first
minute (<= 5 %), no /cmd_vel lost or repeated, no repeated /joint_commands stamp, no DAMPING but
a fall's. Real time: on a machine whose cores are taken by other work the bridge runs late and
the node's 0.1 s sensor timeout trips (the report's `bridge.late_ticks` and the transitions'
reasons say so), so this test runs the node with sensor_timeout_s=0.3; `bench/soak` alone uses
the node's defaults.
"""

from __future__ import annotations

import json
import sys

import pytest
from reemc_tools import proctree

import _sil

MINUTES = 2.0


@pytest.mark.needs_trained_policy
def test_soak_two_minutes(tmp_path):
    if not (_sil.TRAINED_POLICY / "policy.json").exists():
        pytest.fail(f"NEEDS THE TRAINED POLICY: {_sil.TRAINED_POLICY} is missing", pytrace=False)
    _sil.node_binary()  # builds it when missing
    out = tmp_path / "soak"
    argv = [sys.executable, str(_sil.ROOT / "bench" / "soak.py"), "--minutes", str(MINUTES)]
    r = proctree.run(
        # shared CI cores delay the real-time bridge by tens of ms (p99 50-70 ms with a
        # training job beside it): a 0.3 s sensor timeout keeps that from reading as a sensor
        # failure; the planned 2-3 tick dropouts stay below either timeout
        [*argv, "--out", str(out), "--domain", "92", "--node-param", "sensor_timeout_s=0.3"],
        timeout=MINUTES * 60 + 300,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    rep = json.loads((out / "soak.json").read_text())
    summary = {k: rep[k] for k in ("falls", "rss_growth_after_1min", "cmd_vel", "joint_commands")}
    print(json.dumps(summary))
    why = json.dumps(
        {**summary, "transitions": rep["safety_transitions"][:6], "bridge": rep["bridge"]}
    )
    assert (out / "soak.png").stat().st_size > 10_000
    # The stack's part is strict: no DAMPING but a fall's (no stale sensor, no refused input).
    # The policy's part: the shipped reemc_walk_v2 walks every one of 20 random 20 s command
    # sequences in plain MuJoCo (weights/reemc_walk_v2/eval/box_report.json) and fell 0 times
    # in the 1-hour soak (BENCHMARKS §8), so two minutes of it hold no fall. (reemc_walk_v1
    # falls on 2 of those 20 sequences: REEMC_WALK_POLICY does not apply here.)
    falls = [
        x
        for x in rep["safety_transitions"]
        if x["to"] == "DAMPING" and _kind(x["reason"]) in ("fall", "base_too_low")
    ]
    assert rep["damping_entries"] == len(falls), why
    assert rep["falls"] == 0, why
    for who, g in rep["rss_growth_after_1min"].items():
        assert g is not None and g <= 0.05, f"{who} RSS grew {g}: {why}"
    assert rep["cmd_vel"]["lost"] == 0 and rep["cmd_vel"]["repeated"] == 0, why
    assert rep["joint_commands"]["repeated"] == 0, why
    assert rep["planned"]["pushes"] >= 3 and rep["bridge"]["sensor_dropout_ticks"] >= 10, why


def _soak_module():
    sys.path.insert(0, str(_sil.ROOT / "bench"))
    import soak

    return soak


def test_plan_stays_in_the_ranges_and_is_seeded():
    soak = _soak_module()
    lo, hi = [-0.3, -0.3, -0.5], [1.0, 0.3, 0.5]
    p = soak.make_plan(4, 600.0, lo, hi, 0.02)
    assert p == soak.make_plan(4, 600.0, lo, hi, 0.02)
    gaps = [b[0] - a[0] for a, b in zip(p.commands[1:], p.commands[2:], strict=False)]
    assert 0.5 <= min(gaps) and max(gaps) <= 3.0
    cmds = [c for _, c in p.commands]
    assert all(lo[i] <= c[i] <= hi[i] for c in cmds for i in range(3))
    assert 0.1 < sum(c == (0.0, 0.0, 0.0) for c in cmds) / len(cmds) < 0.35
    assert all(d in (0.04, 0.06) for _, d in p.dropouts)
    assert all(40 <= (fx * fx + fy * fy) ** 0.5 <= 120.1 for _, _, fx, fy in p.pushes)
    assert soak.command_at(p, p.commands[5][0] + 1e-6) == p.commands[5][1]


def test_stamp_gaps_and_rss_growth():
    soak = _soak_module()
    assert soak.stamp_gaps([0, 20, 20, 80, 100], 20) == {"lost_ticks": 2, "repeated": 1}
    rows = [{"t": 30, "x": 50}, {"t": 60, "x": 100}, {"t": 90, "x": 103}, {"t": 120, "x": 101}]
    assert abs(soak.rss_growth(rows, "x") - 0.03) < 1e-12
    assert soak.rss_growth(rows[:2], "x") is None


def test_node_overruns_are_told_from_machine_stalls():
    soak = _soak_module()
    rows = [{"t": 0.0}, {"t": 5.0, "node_overruns": 0}, {"t": 10.0, "node_overruns": 2}]
    rows += [{"t": 15.0, "node_overruns": 2}, {"t": 20.0, "node_overruns": 5}]
    # the witness stalled at 7.3 s (inside 5-10 s), not in 15-20 s
    assert soak.node_overruns_by_stall(rows, [7.3]) == {"with_a_machine_stall": 2, "without": 3}
    assert soak.node_overruns_by_stall(rows, []) == {"with_a_machine_stall": 0, "without": 5}
    assert soak.node_overruns_by_stall(rows, [20.5]) == {"with_a_machine_stall": 3, "without": 2}


def _kind(reason: object) -> object:
    """A transition's reason kind (`/policy/state` writes `{"kind": ..., ...}`)."""
    return reason.get("kind") if isinstance(reason, dict) else reason
