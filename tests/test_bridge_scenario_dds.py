"""`sim_bridge --scenario` over DDS: the bridge plays a scenario's variant, faults and /cmd_vel
script in lockstep, and publishes the variant latched. Inside `unshare -n` (test_bridge_dds's
harness), with a stand-in node that answers every tick."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import test_bridge_dds as h

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "weights" / "reemc_walk_v1"
DOMAIN = 71

BATTERY = """
scenarios:
  - name: heavy_dropout
    variant: {payload_kg: 10, imu_rpy_deg: [3, 0, 0]}
    duration_s: 0.6
    seed: 4
    commands:
      steps: [{at_s: 0.0, command: [0.3, 0, 0]}, {at_s: 0.2, command: [0.8, 0.1, 0.2], ramp_s: 0.1}]
    faults: [{kind: sensor_dropout, start_s: 0.4, duration_s: 0.06}]
"""


def inner_scenario_over_dds() -> None:
    h._assert_netns()
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs
    from sim_bridge.scenario import CommandRanges, load_battery

    f = Path(tempfile.mkdtemp()) / "battery.yaml"
    f.write_text(BATTERY)
    scenario = load_battery(f)[0]
    ranges = CommandRanges.from_contract(POLICY)
    node = h.Node()
    # what policy_node reads /cmd_vel with: best effort
    cmd_vel = dds.Reader(
        node.dp, Topic(node.dp, "rt/cmd_vel", msgs.Twist), dds.sensor_qos(depth=100)
    )
    bridge = h.Bridge(
        "--scenario",
        str(f),
        "--scenario-name",
        "heavy_dropout",
        "--policy",
        str(POLICY),
        "--wait-for-peer",
        "30",
        "--lockstep-timeout",
        "5",
    )
    latest: list[tuple[float, float, float]] = []
    used: dict[int, tuple[float, float, float]] = {}
    late: list[dds.Reader] = []

    def policy(t_ns: int, js: msgs.JointState) -> tuple:
        for m in cmd_vel.take(0.0, 1000):
            latest.append((m.linear.x, m.linear.y, m.angular.z))
        used[t_ns] = latest[-1] if latest else (float("nan"),) * 3
        if not late:  # a late joiner still gets the variant (transient local)
            late.append(
                dds.Reader(
                    node.dp,
                    Topic(node.dp, "rt/sim/variant", msgs.String),
                    dds.discovery_qos(depth=1),
                )
            )
        return (list(js.name), list(js.position))

    seen = node.serve(policy, bridge)
    variant_msgs = late[0].take(2.0) if late else []
    stats, log = bridge.wait()

    dt = 20_000_000
    dropped = {k * dt for k in range(20, 23)}  # 0.40, 0.42, 0.44 s
    assert sorted(seen) == [k * dt for k in range(30) if k * dt not in dropped], sorted(seen)
    for t_ns, cmd in used.items():
        assert cmd == scenario.commands.command_at(t_ns / 1e9, ranges), (t_ns, cmd)
    assert stats["scenario"] == "heavy_dropout"
    assert stats["sensor_dropout_ticks"] == 3
    assert stats["lockstep_timeouts"] == 0
    assert stats["variant"]["payload_kg"] == 10.0
    assert [json.loads(m.data) for m in variant_msgs] == [scenario.variant.to_dict()]
    assert "scenario 'heavy_dropout'" in log
    print("ok scenario")


def test_bridge_plays_a_scenario_over_dds():
    out = h.run_in_netns("inner_scenario_over_dds", DOMAIN, module="test_bridge_scenario_dds")
    assert "ok scenario" in out
