"""The preflight's two routes agree (issue 16 item 4): the same scenarios through policy_node and
sim_bridge over DDS (launch_scripts/preflight, lockstep, in private network namespaces) and in
plain MuJoCo through the evaluator (`reemc_train.evaluate.box_sweep.run_scenarios`, the fast
screen during training). A scenario that falls on one route falls on the other, and the mean
tracking errors of those that stand agree within 0.02.

Noise-free variants: with sensor noise the two routes draw different noise and the runs part
ways, as two runs on a real robot would.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
POLICY = REPO / "weights" / "reemc_walk_v1"
TOLERANCE = 0.02

# v1 walks the first two and falls in the last two (issue 13's table: 40 ms, kp x 0.6)
BATTERY = {
    "scenarios": [
        {
            "name": name,
            "variant": {"name": name.split("@")[0], **variant},
            "commands": {"steps": [{"at_s": 2.0, "command": command}]},
            "duration_s": 8.0,
            "seed": 7 + i,
        }
        for i, (name, variant, command) in enumerate(
            [
                ("nominal@fwd1.0", {}, [1.0, 0.0, 0.0]),
                ("heavy@turn", {"payload_kg": 15.0}, [0.5, 0.0, 0.5]),
                ("latency2@fwd1.0", {"latency_periods": 2.0}, [1.0, 0.0, 0.0]),
                ("soft@fwd1.0", {"kp_scale": 0.6}, [1.0, 0.0, 0.0]),
            ]
        )
    ]
}


def test_dds_and_plain_mujoco_routes_agree(tmp_path: Path) -> None:
    from reemc_train.evaluate.box_sweep import run_scenarios
    from reemc_train.evaluate.rollout import Evaluator
    from sim_bridge.scenario import load_battery

    battery = tmp_path / "agreement.yaml"
    battery.write_text(yaml.safe_dump(BATTERY))
    out = tmp_path / "preflight"
    r = subprocess.run(
        [
            str(REPO / "launch_scripts" / "preflight"),
            "--policy",
            str(POLICY),
            "--battery",
            str(battery),
            "--out",
            str(out),
            "--bags",
            "none",
            "--quiet",
        ],
        env=dict(os.environ, REEMC_SKIP_SETUP="1", REEMC_SKIP_BUILD="1"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode in (0, 1), r.stdout + r.stderr  # GO or NO-GO, never a broken setup
    dds = {s["name"]: s for s in json.loads((out / "report.json").read_text())["scenarios"]}
    starts = {s["walking_since_s"] for s in dds.values()}
    assert len(starts) == 1, starts  # every run began walking at the same tick
    scenarios = load_battery(battery)
    plain = run_scenarios(Evaluator(POLICY), scenarios, walk_s=starts.pop())
    rows = []
    for sc, p in zip(scenarios, plain, strict=True):
        d = dds[sc.name]
        rows.append((sc.name, d["fell"], p["fell"], d["err_vx"], p["err_vx"]))
        assert d["fell"] == p["fell"], (sc.name, d, p)
        if not d["fell"]:
            for axis in ("vx", "vy", "yaw"):
                got, want = p[f"err_{axis}"], d[f"err_{axis}"]
                assert abs(got - want) <= TOLERANCE, (sc.name, axis, got, want)
    # the battery does what it says: two stand, two fall
    assert [f for _, f, *_ in rows] == [False, False, True, True], rows
    print("\n".join(f"{n}: fell {a}/{b}, err_vx {c:.3f}/{d:.3f}" for n, a, b, c, d in rows))
