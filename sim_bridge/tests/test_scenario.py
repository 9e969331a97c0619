"""Scenarios as data (`sim_bridge.scenario`): command scripts, batteries, validation."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from sim_bridge.scenario import (
    CommandRanges,
    CommandScript,
    CommandStep,
    Fault,
    RandomCommands,
    Scenario,
    ScenarioError,
    ScenarioPush,
    find_scenario,
    heading_force,
    load_battery,
    scenario_from_dict,
    scenario_to_dict,
)
from sim_bridge.variant import Variant

ROOT = Path(__file__).resolve().parents[2]
RANGES = CommandRanges.from_contract(ROOT / "weights" / "reemc_walk_v1")


def test_ranges_come_from_the_contract():
    assert CommandRanges((-0.3, -0.3, -0.5), (1.0, 0.3, 0.5)) == RANGES
    assert RANGES.clip((2.0, -1.0, 0.1)) == (1.0, -0.3, 0.1)


def test_steps_and_ramps():
    s = CommandScript(
        steps=(
            CommandStep(1.0, (0.5, 0.0, 0.0)),
            CommandStep(3.0, (1.0, 0.2, 0.0), ramp_s=1.0),
            CommandStep(6.0, (2.0, 0.0, -0.9)),  # beyond the ranges: clipped
        )
    )
    assert s.command_at(0.0, RANGES) == (0.0, 0.0, 0.0)
    assert s.command_at(1.0, RANGES) == (0.5, 0.0, 0.0)
    assert s.command_at(3.5, RANGES) == pytest.approx((0.75, 0.1, 0.0))
    assert s.command_at(4.0, RANGES) == (1.0, 0.2, 0.0)
    assert s.command_at(7.0, RANGES) == (1.0, 0.0, -0.5)


def test_random_commands_are_deterministic_within_ranges_and_independent_of_query_order():
    r = RandomCommands(start_s=1.0, every_s=(1.0, 2.0), seed=7, zero_prob=0.2, until_s=50.0)
    a = CommandScript(steps=(CommandStep(0.0, (0.3, 0.0, 0.0)),), random=r)
    ts = np.arange(0.0, 60.0, 0.02)
    seq = [a.command_at(float(t), RANGES) for t in ts]
    # a separately built equal script, queried backwards, gives the same commands
    b = CommandScript(
        steps=(CommandStep(0.0, (0.3, 0.0, 0.0)),),
        random=RandomCommands(start_s=1.0, every_s=(1.0, 2.0), seed=7, zero_prob=0.2, until_s=50.0),
    )
    assert [b.command_at(float(t), RANGES) for t in ts[::-1]][::-1] == seq
    lo, hi = np.array(RANGES.lower), np.array(RANGES.upper)
    arr = np.array(seq)
    assert np.all(arr >= lo)
    assert np.all(arr <= hi)
    assert seq[0] == (0.3, 0.0, 0.0)  # before start_s: the steps
    assert a.command_at(55.0, RANGES) == (0.3, 0.0, 0.0)  # after until_s: the steps again
    changes = a.change_times(60.0, RANGES)
    gaps = np.diff([t for t in changes if 1.0 <= t < 50.0])
    assert np.all(gaps >= 1.0)
    assert np.all(gaps <= 2.0)
    distinct = {c for c, t in zip(seq, ts, strict=True) if 1.0 <= t < 50.0}
    assert len(distinct) >= 20  # ~25-49 changes in 49 s
    assert (0.0, 0.0, 0.0) in distinct  # zero_prob 0.2 over ~30 draws
    other = CommandScript(random=RandomCommands(1.0, (1.0, 2.0), seed=8))
    assert [other.command_at(float(t), RANGES) for t in ts[100:200]] != seq[100:200]


def test_heading_force_rotates_with_yaw():
    yaw = math.radians(30.0)
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    assert np.allclose(
        heading_force(q, (100.0, 0.0)), [100 * math.cos(yaw), 100 * math.sin(yaw), 0]
    )
    assert np.allclose(heading_force((1, 0, 0, 0), (0.0, -50.0)), [0.0, -50.0, 0.0])


def _scenario(**kw):
    base = {
        "name": "s",
        "variant": Variant(),
        "commands": CommandScript(),
        "duration_s": 5.0,
    }
    return Scenario(**{**base, **kw})


def test_round_trip_and_faults():
    s = _scenario(
        name="full",
        variant=Variant(name="full", payload_kg=10.0, latency_periods=2.0),
        commands=CommandScript(
            steps=(CommandStep(0.0, (1.0, 0.0, 0.0), ramp_s=0.5),),
            random=RandomCommands(2.0, (1.0, 3.0), seed=1, until_s=8.0),
        ),
        duration_s=10.0,
        pushes=(ScenarioPush(3.0, 0.2, (0.0, 200.0)),),
        faults=(Fault("sensor_dropout", 4.0, 0.1), Fault("command_drop", 5.0, 0.2)),
        seed=3,
        quick=True,
        axis="mass_kg",
        axis_value=91.17,
    )
    assert scenario_from_dict(scenario_to_dict(s)) == s
    assert scenario_from_dict(yaml.safe_load(yaml.safe_dump(scenario_to_dict(s)))) == s
    assert s.fault_active("sensor_dropout", 4.05)
    assert not s.fault_active("sensor_dropout", 4.1)
    assert not s.fault_active("command_drop", 4.05)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"duration_s": 0.0}, "duration_s must be > 0"),
        ({"faults": (Fault("brownout", 1.0, 0.1),)}, "faults\\[0\\].kind 'brownout' unknown"),
        ({"pushes": (ScenarioPush(1.0, -0.2, (1.0, 0.0)),)}, "pushes\\[0\\].duration_s"),
        ({"axis": "mass"}, "axis 'mass' is not a box axis"),
        (
            {"commands": CommandScript(random=RandomCommands(0.0, (2.0, 1.0), seed=0))},
            "every_s",
        ),
        (
            {
                "commands": CommandScript(
                    steps=(CommandStep(2.0, (0, 0, 0)), CommandStep(1.0, (0, 0, 0)))
                )
            },
            "before the step before it",
        ),
    ],
)
def test_bad_scenarios_name_themselves_and_the_field(kw, match):
    with pytest.raises(ScenarioError, match=f"scenario 's': .*{match}"):
        _scenario(**kw)


BATTERY = """
variants:
  heavy: {payload_kg: 10}
scenarios:
  - name: heavy_walk
    variant: heavy
    duration_s: 10
    commands:
      steps: [{at_s: 0, command: [0.5, 0, 0]}, {at_s: 5, command: [1.0, 0, 0], ramp_s: 1}]
    pushes: [{start_s: 3, duration_s: 0.2, force_xy: [200, 0]}]
    quick: true
    axis: mass_kg
    axis_value: 91.17
  - name: soft_random
    variant: {kp_scale: 0.6}
    duration_s: 20
    commands: {random: {start_s: 1, every_s: [1, 2], seed: 3}}
    faults: [{kind: sensor_dropout, start_s: 2, duration_s: 0.1}]
  - name: from_file
    variant: lab.yaml
    duration_s: 3
"""


def test_battery_loads_variants_inline_by_name_and_by_file(tmp_path):
    (tmp_path / "lab.yaml").write_text("imu_rpy_deg: [3, 0, 0]\n")
    f = tmp_path / "battery.yaml"
    f.write_text(BATTERY)
    b = load_battery(f)
    assert [s.name for s in b] == ["heavy_walk", "soft_random", "from_file"]
    assert b[0].variant == Variant(name="heavy", payload_kg=10.0)
    assert b[0].quick
    assert b[1].variant == Variant(name="soft_random", kp_scale=0.6)
    assert b[2].variant == Variant(name="lab", imu_rpy_deg=(3.0, 0.0, 0.0))
    assert find_scenario(b, "soft_random") is b[1]
    with pytest.raises(ScenarioError, match="no scenario 'x'"):
        find_scenario(b, "x")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda d: d["scenarios"][1]["variant"].update(payload_body="torso"),
            "'soft_random'.*unknown body 'torso'",
        ),
        (
            lambda d: d["scenarios"][1]["variant"].update(kp_scale=-1),
            "'soft_random'.*kp_scale must be > 0",
        ),
        (
            lambda d: d["scenarios"][1].update(pushes=[{"start_s": 1}]),
            "'soft_random'.*pushes\\[0\\]",
        ),
        (lambda d: d["scenarios"][1].update(speed=2), "'soft_random'.*unknown key.*speed"),
        (lambda d: d["scenarios"][0].update(variant="missing.yaml"), "'heavy_walk'.*missing.yaml"),
        (lambda d: d["scenarios"][1]["faults"][0].update(kind="boom"), "'soft_random'.*'boom'"),
        (
            lambda d: d["scenarios"][1]["commands"]["random"].pop("seed"),
            "'soft_random'.*seed missing",
        ),
        (lambda d: d["scenarios"][2].update(name="heavy_walk"), "'heavy_walk' appears twice"),
        (lambda d: d["scenarios"][1].update(duration_s=float("nan")), "'soft_random'.*duration_s"),
        (lambda d: d["variants"]["heavy"].update(payload_kg=-3), "variant 'heavy'.*payload_kg"),
    ],
)
def test_a_broken_scenario_stops_the_battery_with_its_name(tmp_path, edit, match):
    (tmp_path / "lab.yaml").write_text("imu_rpy_deg: [3, 0, 0]\n")
    d = yaml.safe_load(BATTERY)
    edit(d)
    f = tmp_path / "battery.yaml"
    f.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=match):
        load_battery(f)


def test_battery_file_errors(tmp_path):
    f = tmp_path / "b.yaml"
    f.write_text("scenarios: []\n")
    with pytest.raises(ScenarioError, match="non-empty list"):
        load_battery(f)
    f.write_text("scenario: []\n")
    with pytest.raises(ScenarioError, match="unknown key"):
        load_battery(f)
    with pytest.raises(ScenarioError, match=r"nope\.yaml"):
        load_battery(tmp_path / "nope.yaml")
