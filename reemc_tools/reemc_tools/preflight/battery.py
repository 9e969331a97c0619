"""The default preflight battery, generated from the robustness box (`sim_bridge.box.AXES`).

`python -m reemc_tools.preflight.battery` (re)writes
`sim_bridge/sim_bridge/batteries/default.yaml`; a test checks the shipped file is what this
generates, so the battery follows the box. The battery itself is data: the preflight, the
bridge (`sim_bridge --scenario`) and the plain-MuJoCo evaluator read the YAML, not this module.

Scenario names are `<group>:<row>@<command>`; the report's heatmaps are laid out by them
(group = a box axis, `corner`, `push` or `fault`; row = the axis value; column = the command).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from reemc_tools.topics import ROOT

DEFAULT_BATTERY = ROOT / "sim_bridge" / "sim_bridge" / "batteries" / "default.yaml"

DURATION_S = 10.0
#: commands start here (the node stands up for ~2.5 s first and ignores them until WALKING)
CMD_START_S = 2.0
#: scripted commands change here (a second corner of the same kind)
CMD_SWITCH_S = 6.5
#: pushes land here, well into the walk
PUSH_AT_S = 6.0
PUSH_N = 200.0
PUSH_S = 0.2
WALK_PUSH = (0.5, 0.0, 0.0)

#: per variant: label -> command steps (at_s, (vx, vy, yaw rate)); "random" is seeded changes
COMMANDS: dict[str, list[tuple[float, tuple[float, float, float]]]] = {
    "fwd1.0": [(CMD_START_S, (1.0, 0.0, 0.0))],
    "side": [(CMD_START_S, (0.0, 0.3, 0.0)), (CMD_SWITCH_S, (0.0, -0.3, 0.0))],
    "turn": [(CMD_START_S, (1.0, 0.0, 0.5)), (CMD_SWITCH_S, (1.0, 0.0, -0.5))],
    "random": [],
}

#: the four combined corners: per axis (box.AXES order) which half-way point (lo / hi side)
CORNERS: tuple[tuple[str, ...], ...] = (
    # mass, latency, kp, kd, effort, friction, imu roll, imu pitch, noise, encoder offset
    ("hi", "hi", "lo", "lo", "lo", "lo", "hi", "hi", "hi", "hi"),
    ("lo", "hi", "hi", "hi", "lo", "lo", "lo", "lo", "hi", "lo"),
    ("hi", "hi", "hi", "lo", "lo", "hi", "lo", "hi", "hi", "lo"),
    ("lo", "hi", "lo", "hi", "lo", "lo", "hi", "lo", "hi", "hi"),
)

#: which scenarios `--quick` runs: (group:row, command)
QUICK: tuple[tuple[str, str], ...] = (
    ("nominal:0", "fwd1.0"),
    ("nominal:0", "random"),
    ("mass_kg:hi", "fwd1.0"),
    ("latency_periods:hi", "fwd1.0"),
    ("kp_scale:lo", "fwd1.0"),
    ("imu_roll_deg:hi", "fwd1.0"),
    ("friction:lo", "side"),
    ("effort_blend:lo", "turn"),
    ("corner:1", "random"),
)
QUICK_PUSHES = (0, 90)


def _clean(d: dict[str, Any]) -> dict[str, Any]:
    """A variant's fields without the defaults (the YAML stays readable)."""
    from sim_bridge.variant import Variant

    default = Variant(name=str(d["name"])).to_dict()
    out = {k: v for k, v in d.items() if k == "name" or v != default[k]}
    return {k: _num(v) if isinstance(v, float) else v for k, v in out.items()}


def _num(v: float) -> float:
    return round(float(v), 4)


def _variant(name: str, **axes: float) -> dict[str, Any]:
    from sim_bridge.variant import Variant

    axes = {k: _num(v) for k, v in axes.items()}
    return _clean(Variant.from_box(name=name, **axes).to_dict())


def _commands(label: str, seed: int) -> dict[str, Any]:
    if label == "random":
        return {"random": {"start_s": CMD_START_S, "every_s": [1.0, 2.0], "seed": seed}}
    return {"steps": [{"at_s": at, "command": list(c)} for at, c in COMMANDS[label]]}


def generate() -> dict[str, Any]:
    """The default battery as plain data (`{variants, scenarios}`)."""
    from sim_bridge import box

    variants: dict[str, dict[str, Any]] = {}
    scenarios: list[dict[str, Any]] = []
    nominal_noise = box.AXIS["noise_scale"].nominal
    quick = set(QUICK)

    def add_variant(
        group: str, row: str, axis: str | None, value: float | None, **ax: float
    ) -> None:
        key = f"{group}:{row}"
        variants[key] = _variant(key, **ax)
        for ci, label in enumerate(COMMANDS):
            seed = 1000 + 10 * len(variants) + ci
            scenarios.append(
                {
                    "name": f"{key}@{label}",
                    "variant": key,
                    "commands": _commands(label, seed),
                    "duration_s": DURATION_S,
                    "seed": seed,
                    "quick": (key, label) in quick,
                    "axis": axis,
                    "axis_value": None if value is None else _num(value),
                }
            )

    # the model with the box's nominal sensor noise
    add_variant("nominal", "0", None, None, noise_scale=nominal_noise)
    # each axis at both extremes, the others nominal
    for a in box.AXES:
        for row, value in (("lo", a.lo), ("hi", a.hi)):
            ax = {"noise_scale": nominal_noise, a.name: value}
            add_variant(a.name, row, a.name, value, **ax)
    # combined corners: every axis half-way to one of its extremes
    for i, pattern in enumerate(CORNERS, start=1):
        ax = {}
        for a, side in zip(box.AXES, pattern, strict=True):
            lo, hi = a.half()
            ax[a.name] = lo if side == "lo" else hi
        add_variant("corner", str(i), None, None, **ax)
    # pushes from 8 directions while walking 0.5 m/s (heading frame), nominal robot
    nominal_key = "nominal:0"
    for k in range(8):
        deg = 45 * k
        rad = math.radians(deg)
        fxy = [_num(PUSH_N * math.cos(rad)), _num(PUSH_N * math.sin(rad))]
        scenarios.append(
            {
                "name": f"push:{deg:03d}deg@walk0.5",
                "variant": nominal_key,
                "commands": {"steps": [{"at_s": CMD_START_S, "command": list(WALK_PUSH)}]},
                "duration_s": DURATION_S,
                "pushes": [{"start_s": PUSH_AT_S, "duration_s": PUSH_S, "force_xy": fxy}],
                "seed": 2000 + k,
                "quick": deg in QUICK_PUSHES,
                "axis": None,
                "axis_value": None,
            }
        )
    # one fault per kind while walking 0.5 m/s: shorter than the node's sensor timeout (0.1 s)
    # for a dropout; five ticks of held targets for a command drop
    for kind, dur in (("sensor_dropout", 0.08), ("command_drop", 0.1)):
        scenarios.append(
            {
                "name": f"fault:{kind}@walk0.5",
                "variant": nominal_key,
                "commands": {"steps": [{"at_s": CMD_START_S, "command": list(WALK_PUSH)}]},
                "duration_s": DURATION_S,
                "faults": [{"kind": kind, "start_s": PUSH_AT_S, "duration_s": dur}],
                "seed": 3000 + len(scenarios),
                "quick": True,
                "axis": None,
                "axis_value": None,
            }
        )
    return {"variants": variants, "scenarios": scenarios}


HEADER = """\
# The default preflight battery: the robustness box (sim_bridge/box.py, DESIGN.md §9).
# GENERATED by `python -m reemc_tools.preflight.battery` from box.AXES; do not edit by hand
# (a test checks this file is what the generator writes).
#
# - nominal:0        the MJCF with the box's nominal sensor noise (1x training's)
# - <axis>:lo / :hi  each box axis at each extreme, the other axes nominal
# - corner:1..4      every axis half-way from nominal to one of its extremes
# - push:<deg>       200 N x 0.2 s at t = 6 s from 8 directions (heading frame), walking 0.5 m/s
# - fault:<kind>     one fault per kind at t = 6 s, walking 0.5 m/s
# Commands per variant: fwd1.0 (1.0 m/s), side (vy +0.3 then -0.3), turn (1.0 m/s with yaw
# +0.5 then -0.5), random (a new command every 1-2 s, seeded). `quick: true` marks the
# `preflight --quick` subset.
"""


def render() -> str:
    import yaml

    body = yaml.safe_dump(generate(), sort_keys=False, default_flow_style=None, width=100)
    return HEADER + body


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="preflight-battery", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=DEFAULT_BATTERY)
    p.add_argument("--check", action="store_true", help="exit 1 if the file differs")
    a = p.parse_args(argv)
    text = render()
    if a.check:
        same = a.out.exists() and a.out.read_text() == text
        print(f"{a.out}: {'up to date' if same else 'differs from the generator'}")
        return 0 if same else 1
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
