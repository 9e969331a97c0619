"""Closed-loop walking in lockstep: the demo (sim_bridge + policy_node over DDS, inside its own
`unshare -n` namespace) with the shipped policy (weights/reemc_walk_v2), checked from
/sim/ground_truth and /policy/state.

Marked `needs_trained_policy`: with the random policy these cannot pass, so they FAIL with a
clear message while weights/reemc_walk_v2 is missing (never skip: a skipped walking check would
read as a pass). Until the policy exists, deselect them with `-m "not needs_trained_policy"`.

The thresholds below are the lead engineer's to set (docs/ and README state the claims).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

import _sil
import test_bridge_dds as h

ROOT = Path(__file__).resolve().parent.parent
# REEMC_WALK_POLICY=weights/<other> runs the same checks against another export (e.g. a
# candidate checkpoint, or random_init to see the harness fail on the thresholds)
POLICY = Path(os.environ.get("REEMC_WALK_POLICY", _sil.TRAINED_POLICY)).resolve()

pytestmark = pytest.mark.needs_trained_policy

# --- thresholds (owned by the lead) ----------------------------------------------------------
FORWARD_MIN_M = 7.0  # 1.0 m/s for 10 s: at least 70 % of the commanded 10 m
FORWARD_MAX_LATERAL_M = 1.5  # drift sideways over those 10 s
TURN_MIN_RAD = 2.1  # 0.5 rad/s for 6 s: at least 70 % of 3 rad
STAND_MAX_DRIFT_M = 0.25  # zero command for 8 s
STALE_MAX_SPEED = 0.15  # m/s, mean |v| over the last 2 s after /cmd_vel stopped
MIN_HEIGHT_M = 0.7  # the training's termination height


def _require_policy() -> None:
    if not (POLICY / "policy.json").exists():
        pytest.fail(
            f"NEEDS THE TRAINED POLICY: {POLICY.relative_to(ROOT)} is missing, so the closed-loop "
            "walking check cannot run (the random policy does not walk). Export it with "
            "reemc-export, or deselect with -m 'not needs_trained_policy'.",
            pytrace=False,
        )


def _demo(tmp_path: Path, script: str, domain: int) -> dict:
    _require_policy()
    if not h._netns_available():
        pytest.fail("needs `unshare -n` to keep DDS on this host", pytrace=False)
    out = tmp_path / "demo"
    r = subprocess.run(
        [
            *_sil.demo_argv(out, POLICY),
            "--script",
            script,
            "--no-bag",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
    )
    print(r.stdout[-4000:])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "private namespace (lo only)" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    stats = json.loads((out / "bridge_stats.json").read_text())
    assert stats["lockstep_timeouts"] == 0, stats
    return s


def _no_fall(s: dict) -> None:
    assert s["falls"] == 0, s
    assert s["min_height_m"] >= MIN_HEIGHT_M, s["min_height_m"]
    damping = [t for t in s["transitions"] if t["to"] == "DAMPING"]
    assert not damping, f"the node went to DAMPING: {damping}"
    assert s["final_mode"] == "WALKING", s["final_mode"]


def test_walks_forward_1mps_for_10s_without_falling(tmp_path):
    s = _demo(tmp_path, "stand:4:0,0,0;forward:10:1,0,0", 81)
    _no_fall(s)
    fwd = s["segments"][1]
    assert fwd["forward_m"] >= FORWARD_MIN_M, (
        f"walked {fwd['forward_m']:.2f} m forward in 10 s at 1.0 m/s (need {FORWARD_MIN_M})"
    )
    lateral = fwd["distance_m"] ** 2 - fwd["forward_m"] ** 2
    assert math.sqrt(max(lateral, 0.0)) <= FORWARD_MAX_LATERAL_M, fwd


def test_turns_in_place(tmp_path):
    s = _demo(tmp_path, "stand:4:0,0,0;turn:6:0,0,0.5", 82)
    _no_fall(s)
    turn = s["segments"][1]
    assert turn["yaw_change_rad"] >= TURN_MIN_RAD, (
        f"turned {turn['yaw_change_rad']:.2f} rad in 6 s at 0.5 rad/s (need {TURN_MIN_RAD})"
    )


def test_stands_still_on_zero_command(tmp_path):
    s = _demo(tmp_path, "stand:4:0,0,0;still:8:0,0,0", 83)
    _no_fall(s)
    still = s["segments"][1]
    assert still["distance_m"] <= STAND_MAX_DRIFT_M, still


def test_stale_cmd_vel_stops_and_stands(tmp_path):
    s = _demo(tmp_path, "stand:4:0,0,0;walk:4:0.5,0,0;quiet:3:none;quiet_end:3:none", 84)
    _no_fall(s)
    walk, end = s["segments"][1], s["segments"][3]
    assert walk["forward_m"] > 0.5, walk  # it did walk before /cmd_vel went quiet
    last = s["final_state"]
    assert last["command_stale"] is True and last["command"] == [0.0, 0.0, 0.0], last
    # the last 2 s (quiet_end minus its first second): standing
    assert end["samples"] > 0, end
    speed = math.hypot(end["measured_mean"][0], end["measured_mean"][1])
    assert speed <= STALE_MAX_SPEED, end
