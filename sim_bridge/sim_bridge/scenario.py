"""Scenarios as data: a robot variant, a command script, pushes and faults, over a duration.

A battery file (YAML) lists scenarios; the bridge plays one itself (`sim_bridge --scenario`),
the plain-MuJoCo evaluator plays the same ones, and both must agree. So everything here is
pure and deterministic: `CommandScript.command_at(t, ranges)` depends only on the script and
t (its random changes come from their own generator, seeded by the script), pushes are keyed
by sim time, and the heading frame of a push is fixed by `heading_force` at its onset.

The command ranges are the contract's (`policy.json` "commands"); `CommandRanges` reads them
there rather than restating them.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from sim_bridge.variant import Variant, VariantError

FloatArray = npt.NDArray[np.float64]
Command = tuple[float, float, float]

FAULT_KINDS = ("sensor_dropout", "command_drop")


class ScenarioError(ValueError):
    """A scenario that cannot be played; the message names the scenario and the field."""


def tick_time(k: int, control_period_s: float) -> float:
    """Sim time of tick k as every player computes it: integer nanoseconds / 1e9, the double
    nearest the true time (k * 0.02 is not always: a fault or a step at 6.0 s must start on the
    same tick in the bridge and in the plain-MuJoCo evaluator)."""
    return k * round(control_period_s * 1e9) / 1e9


# --------------------------------------------------------------------------------------------
# commands


# policy_node's default cmd_max_rate (m/s², m/s², rad/s² per second of each axis): how fast the
# command the policy gets follows a new one (policy_node `core/command.rs`)
NODE_CMD_MAX_RATE = (1.0, 1.0, 2.0)


def node_rate_limited(
    t: npt.ArrayLike,
    command: npt.ArrayLike,
    start_s: float,
    dt: float,
    max_rate: Sequence[float] = NODE_CMD_MAX_RATE,
) -> FloatArray:
    """(n, 3): the command the node gives its policy at control ticks `t` (s, ascending, `dt`
    apart), when `command` (n, 3, clamped to the ranges) is what it is sent: zero before
    WALKING's start `start_s`, then from zero by at most `max_rate * dt` per tick, as
    `CommandFilter::update` does."""
    t = np.asarray(t, dtype=np.float64)
    cmd = np.asarray(command, dtype=np.float64).reshape(-1, 3)
    step = np.asarray(max_rate, dtype=np.float64) * dt
    out = np.zeros_like(cmd)
    cur = np.zeros(3)
    for k in np.flatnonzero(t >= start_s - 1e-9):
        cur = cur + np.clip(cmd[k] - cur, -step, step)
        out[k] = cur
    return out


@dataclass(frozen=True)
class CommandRanges:
    """(vx, vy, yaw rate) lower and upper bounds: the contract's `commands`."""

    lower: Command
    upper: Command

    def __post_init__(self) -> None:
        for lo, hi in zip(self.lower, self.upper, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"command ranges {self.lower}..{self.upper} are not ordered")

    @staticmethod
    def from_contract(contract: Mapping[str, Any] | str | Path) -> CommandRanges:
        """From a policy contract: its dict, its policy.json, or the policy's directory."""
        if not isinstance(contract, Mapping):
            p = Path(contract)
            contract = json.loads((p / "policy.json" if p.is_dir() else p).read_text())
        c = contract["commands"]
        lo, hi = (tuple(float(x) for x in c[k]) for k in ("lower", "upper"))
        return CommandRanges((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]))

    def clip(self, cmd: Sequence[float]) -> Command:
        return (
            min(max(float(cmd[0]), self.lower[0]), self.upper[0]),
            min(max(float(cmd[1]), self.lower[1]), self.upper[1]),
            min(max(float(cmd[2]), self.lower[2]), self.upper[2]),
        )


@dataclass(frozen=True)
class CommandStep:
    """From `at_s` on, `command`; reached linearly over `ramp_s` from the command at `at_s`."""

    at_s: float
    command: Command
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "command", tuple(self.command))


@dataclass(frozen=True)
class RandomCommands:
    """From `start_s` (until `until_s`) a new uniform command every `every_s` (lo, hi) seconds.

    Each new command is zero with probability `zero_prob`, as training's are sometimes.
    """

    start_s: float
    every_s: tuple[float, float]
    seed: int
    zero_prob: float = 0.15
    until_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "every_s", tuple(self.every_s))


@functools.lru_cache(maxsize=64)
def _random_changes(
    rc: RandomCommands, ranges: CommandRanges, n: int
) -> tuple[tuple[float, Command], ...]:
    """The first n (time, command) changes. Drawn one change at a time from one generator, so
    a longer list always starts with the shorter one (command_at does not depend on how far
    the schedule was drawn)."""
    rng = np.random.default_rng(rc.seed)
    lo, hi = np.array(ranges.lower), np.array(ranges.upper)
    t = rc.start_s
    out: list[tuple[float, Command]] = []
    for _ in range(n):
        c = rng.uniform(lo, hi)
        if rng.random() < rc.zero_prob:
            c = np.zeros(3)
        out.append((t, (float(c[0]), float(c[1]), float(c[2]))))
        t += float(rng.uniform(rc.every_s[0], rc.every_s[1]))
    return tuple(out)


@dataclass(frozen=True)
class CommandScript:
    """Steps (and ramps) plus, optionally, random changes that override them in their window.

    Before the first step the command is zero. Inside [random.start_s, random.until_s) the
    random changes rule; outside it, the steps.
    """

    steps: tuple[CommandStep, ...] = ()
    random: RandomCommands | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", tuple(self.steps))

    def command_at(self, t: float, ranges: CommandRanges) -> Command:
        """The command at sim time t, within `ranges`. Pure and deterministic."""
        r = self.random
        if r is not None and t >= r.start_s and (r.until_s is None or t < r.until_s):
            n = 16
            while True:
                changes = _random_changes(r, ranges, n)
                if changes[-1][0] > t:
                    break
                n *= 2
            cmd = next(c for ts, c in reversed(changes) if ts <= t)
            return ranges.clip(cmd)
        return ranges.clip(self._step_command(t))

    def _step_command(self, t: float) -> Command:
        cmd: Command = (0.0, 0.0, 0.0)
        for s in self.steps:  # sorted by at_s (validated)
            if t < s.at_s:
                break
            if s.ramp_s > 0.0 and t < s.at_s + s.ramp_s:
                a = (t - s.at_s) / s.ramp_s
                return (
                    cmd[0] + a * (s.command[0] - cmd[0]),
                    cmd[1] + a * (s.command[1] - cmd[1]),
                    cmd[2] + a * (s.command[2] - cmd[2]),
                )
            cmd = s.command
        return cmd

    def change_times(self, until_s: float, ranges: CommandRanges) -> list[float]:
        """When the command starts changing, up to `until_s` (for reports: segments)."""
        out = [s.at_s for s in self.steps if s.at_s < until_s]
        r = self.random
        if r is not None:
            end = until_s if r.until_s is None else min(until_s, r.until_s)
            n = 16
            while _random_changes(r, ranges, n)[-1][0] < end:
                n *= 2
            out += [ts for ts, _ in _random_changes(r, ranges, n) if ts < end]
            if r.until_s is not None and r.until_s < until_s:
                out.append(r.until_s)
        return sorted(set(out))


# --------------------------------------------------------------------------------------------
# pushes and faults


@dataclass(frozen=True)
class ScenarioPush:
    """`force_xy` newtons for `duration_s` from `start_s`, in the base's heading (yaw-only)
    frame as it is at the onset: (100, 0) pushes the robot forward, whichever way it faces."""

    start_s: float
    duration_s: float
    force_xy: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_xy", tuple(self.force_xy))

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


def heading_force(base_quat_wxyz: Sequence[float], force_xy: Sequence[float]) -> FloatArray:
    """The world-frame force (x, y, 0) of `force_xy` given in the heading frame of the base."""
    w, x, y, z = (float(v) for v in base_quat_wxyz)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    c, s = math.cos(yaw), math.sin(yaw)
    fx, fy = float(force_xy[0]), float(force_xy[1])
    return np.array([c * fx - s * fy, s * fx + c * fy, 0.0])


@dataclass(frozen=True)
class Fault:
    """`sensor_dropout`: no sensor message for the ticks in the window; `command_drop`: the
    robot ignores the commands of those ticks (keeps its previous targets)."""

    kind: str
    start_s: float
    duration_s: float

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


# --------------------------------------------------------------------------------------------
# the scenario


@dataclass(frozen=True)
class Scenario:
    name: str
    variant: Variant
    commands: CommandScript
    duration_s: float
    pushes: tuple[ScenarioPush, ...] = ()
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    #: part of the quick battery (`preflight --quick`)
    quick: bool = False
    #: the box axis this scenario probes and its value there (for heatmaps); None: no one axis
    axis: str | None = None
    axis_value: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pushes", tuple(self.pushes))
        object.__setattr__(self, "faults", tuple(self.faults))
        _check_scenario(self)

    def fault_active(self, kind: str, t: float) -> bool:
        return any(f.kind == kind and f.active(t) for f in self.faults)


def _check_scenario(s: Scenario) -> None:
    def err(msg: str) -> ScenarioError:
        return ScenarioError(f"scenario {s.name!r}: {msg}")

    def finite(label: str, v: object, minimum: float | None = None) -> None:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise err(f"{label} must be a finite number, got {v!r}")
        if minimum is not None and v < minimum:
            raise err(f"{label} must be >= {minimum}, got {v!r}")

    if not isinstance(s.name, str) or not s.name:
        raise ScenarioError(f"a scenario needs a non-empty name, got {s.name!r}")
    if not isinstance(s.variant, Variant):
        raise err("variant must be a Variant")
    finite("duration_s", s.duration_s, 0.0)
    if s.duration_s <= 0.0:
        raise err(f"duration_s must be > 0, got {s.duration_s}")
    if isinstance(s.seed, bool) or not isinstance(s.seed, int) or s.seed < 0:
        raise err(f"seed must be an integer >= 0, got {s.seed!r}")
    last = -math.inf
    for i, st in enumerate(s.commands.steps):
        finite(f"commands.steps[{i}].at_s", st.at_s, 0.0)
        finite(f"commands.steps[{i}].ramp_s", st.ramp_s, 0.0)
        if len(st.command) != 3:
            raise err(f"commands.steps[{i}].command needs (vx, vy, yaw), got {st.command!r}")
        for c in st.command:
            finite(f"commands.steps[{i}].command", c)
        if st.at_s < last:
            raise err(f"commands.steps[{i}].at_s {st.at_s} is before the step before it")
        last = st.at_s
    r = s.commands.random
    if r is not None:
        finite("commands.random.start_s", r.start_s, 0.0)
        if len(r.every_s) != 2:
            raise err(f"commands.random.every_s is (lo, hi), got {r.every_s!r}")
        for v in r.every_s:
            finite("commands.random.every_s", v)
        if not 0.0 < r.every_s[0] <= r.every_s[1]:
            raise err(f"commands.random.every_s {r.every_s} must be 0 < lo <= hi")
        if isinstance(r.seed, bool) or not isinstance(r.seed, int) or r.seed < 0:
            raise err(f"commands.random.seed must be an integer >= 0, got {r.seed!r}")
        finite("commands.random.zero_prob", r.zero_prob, 0.0)
        if r.zero_prob > 1.0:
            raise err(f"commands.random.zero_prob must be <= 1, got {r.zero_prob}")
        if r.until_s is not None:
            finite("commands.random.until_s", r.until_s, r.start_s)
    for i, p in enumerate(s.pushes):
        finite(f"pushes[{i}].start_s", p.start_s, 0.0)
        finite(f"pushes[{i}].duration_s", p.duration_s, 0.0)
        if len(p.force_xy) != 2:
            raise err(f"pushes[{i}].force_xy needs (fx, fy), got {p.force_xy!r}")
        for v in p.force_xy:
            finite(f"pushes[{i}].force_xy", v)
    for i, f in enumerate(s.faults):
        if f.kind not in FAULT_KINDS:
            raise err(f"faults[{i}].kind {f.kind!r} unknown; known {list(FAULT_KINDS)}")
        finite(f"faults[{i}].start_s", f.start_s, 0.0)
        finite(f"faults[{i}].duration_s", f.duration_s, 0.0)
    if s.axis is not None:
        from sim_bridge import box

        if s.axis not in box.AXIS:
            raise err(f"axis {s.axis!r} is not a box axis; known {list(box.AXIS)}")
    if s.axis_value is not None:
        finite("axis_value", s.axis_value)


# --------------------------------------------------------------------------------------------
# plain data


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """Plain data (YAML / JSON), the variant inline; `scenario_from_dict` reads it back."""
    cmds: dict[str, Any] = {
        "steps": [
            {"at_s": st.at_s, "command": list(st.command), "ramp_s": st.ramp_s}
            for st in s.commands.steps
        ]
    }
    if s.commands.random is not None:
        r = s.commands.random
        cmds["random"] = {
            "start_s": r.start_s,
            "every_s": list(r.every_s),
            "seed": r.seed,
            "zero_prob": r.zero_prob,
            "until_s": r.until_s,
        }
    return {
        "name": s.name,
        "variant": s.variant.to_dict(),
        "commands": cmds,
        "duration_s": s.duration_s,
        "pushes": [
            {"start_s": p.start_s, "duration_s": p.duration_s, "force_xy": list(p.force_xy)}
            for p in s.pushes
        ],
        "faults": [
            {"kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s} for f in s.faults
        ],
        "seed": s.seed,
        "quick": s.quick,
        "axis": s.axis,
        "axis_value": s.axis_value,
    }


def _keys(where: str, d: Any, cls: type, extra: Sequence[str] = ()) -> dict[str, Any]:
    """`d` as a dict after checking it names only `cls`'s fields (and `extra`)."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(d).__name__}")
    known = {f.name for f in fields(cls)} | set(extra)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known {sorted(known)}")
    return dict(d)


def _num(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{where}: expected a number, got {v!r}")
    return float(v)


def _nums(where: str, v: Any, n: int) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise ValueError(f"{where}: expected {n} numbers, got {v!r}")
    return tuple(_num(where, x) for x in v)


def _bool(where: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"{where}: expected true or false, got {v!r}")
    return v


def _int(where: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{where}: expected an integer, got {v!r}")
    return v


def scenario_from_dict(
    d: Mapping[str, Any],
    base_dir: Path | None = None,
    variants: Mapping[str, Variant] | None = None,
) -> Scenario:
    """A scenario from plain data. `variant` is a mapping of fields (inline), the path of a
    variant YAML file (relative to `base_dir`), or the name of an entry of `variants`
    (a battery's shared `variants:` table). Errors are ScenarioError naming the scenario."""
    name = d.get("name") if isinstance(d, Mapping) else None
    label = name if isinstance(name, str) and name else "<unnamed>"
    try:
        return _scenario_from_dict(d, base_dir, variants or {})
    except ScenarioError:
        raise
    except (ValueError, TypeError, KeyError, OSError) as e:
        raise ScenarioError(f"scenario {label!r}: {e}") from None


def _scenario_from_dict(
    d: Mapping[str, Any], base_dir: Path | None, variants: Mapping[str, Variant]
) -> Scenario:
    kw = _keys("scenario", d, Scenario)
    if "name" not in kw:
        raise ValueError("name missing")
    if "duration_s" not in kw:
        raise ValueError("duration_s missing")
    v = kw.get("variant", {})
    if isinstance(v, str):
        if v in variants:
            variant = variants[v]
        else:
            p = Path(v)
            if not p.is_absolute() and base_dir is not None:
                p = base_dir / p
            if not p.exists():
                known = f" or one of the battery's variants {sorted(variants)}" if variants else ""
                raise ValueError(f"variant {v!r} is not a file{known}")
            variant = Variant.load(p)
    elif isinstance(v, Mapping):
        v = dict(v)
        v.setdefault("name", kw["name"])
        variant = Variant.from_dict(v)
    else:
        raise ValueError(f"variant: expected a mapping or a file name, got {v!r}")

    c = _keys("commands", kw.get("commands") or {}, CommandScript)
    steps = []
    for i, st in enumerate(c.get("steps") or ()):
        where = f"commands.steps[{i}]"
        st = _keys(where, st, CommandStep)
        steps.append(
            CommandStep(
                at_s=_num(f"{where}.at_s", st.get("at_s", 0.0)),
                command=_nums(f"{where}.command", st.get("command"), 3),  # type: ignore[arg-type]
                ramp_s=_num(f"{where}.ramp_s", st.get("ramp_s", 0.0)),
            )
        )
    random = None
    if c.get("random") is not None:
        r = _keys("commands.random", c["random"], RandomCommands)
        for k in ("start_s", "every_s", "seed"):
            if k not in r:
                raise ValueError(f"commands.random.{k} missing")
        until = r.get("until_s")
        random = RandomCommands(
            start_s=_num("commands.random.start_s", r["start_s"]),
            every_s=_nums("commands.random.every_s", r["every_s"], 2),  # type: ignore[arg-type]
            seed=_int("commands.random.seed", r["seed"]),
            zero_prob=_num("commands.random.zero_prob", r.get("zero_prob", 0.15)),
            until_s=None if until is None else _num("commands.random.until_s", until),
        )
    pushes = []
    for i, p in enumerate(kw.get("pushes") or ()):
        where = f"pushes[{i}]"
        p = _keys(where, p, ScenarioPush)
        pushes.append(
            ScenarioPush(
                start_s=_num(f"{where}.start_s", p.get("start_s")),
                duration_s=_num(f"{where}.duration_s", p.get("duration_s")),
                force_xy=_nums(f"{where}.force_xy", p.get("force_xy"), 2),  # type: ignore[arg-type]
            )
        )
    faults = []
    for i, f in enumerate(kw.get("faults") or ()):
        where = f"faults[{i}]"
        f = _keys(where, f, Fault)
        faults.append(
            Fault(
                kind=str(f.get("kind")),
                start_s=_num(f"{where}.start_s", f.get("start_s")),
                duration_s=_num(f"{where}.duration_s", f.get("duration_s")),
            )
        )
    av = kw.get("axis_value")
    return Scenario(
        name=str(kw["name"]),
        variant=variant,
        commands=CommandScript(steps=tuple(steps), random=random),
        duration_s=_num("duration_s", kw["duration_s"]),
        pushes=tuple(pushes),
        faults=tuple(faults),
        seed=_int("seed", kw.get("seed", 0)),
        quick=_bool("quick", kw.get("quick", False)),
        axis=kw.get("axis"),
        axis_value=None if av is None else _num("axis_value", av),
    )


# --------------------------------------------------------------------------------------------
# battery files


@dataclass(frozen=True)
class _BatteryKeys:
    scenarios: list[Any] = field(default_factory=list)
    variants: dict[str, Any] = field(default_factory=dict)


def load_battery(path: str | Path, model: mujoco.MjModel | None = None) -> list[Scenario]:
    """A battery YAML: `{scenarios: [...]}` and, optionally, `variants: {name: fields}` that
    scenarios can name. A broken scenario stops loading with its name (ScenarioError); so do
    two scenarios with one name. Each variant is validated against `model` (default: the
    project's MJCF), so an unknown body or joint is caught here, not halfway through a run."""
    import yaml

    if model is None:
        from sim_bridge.model import MODEL_PATH

        model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))

    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ScenarioError(f"battery {p}: {e}") from None
    try:
        top = _keys(f"battery {p}", doc, _BatteryKeys)
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    shared: dict[str, Variant] = {}
    for vname, vd in (top.get("variants") or {}).items():
        try:
            vd = dict(vd or {})
            vd.setdefault("name", vname)
            shared[vname] = Variant.from_dict(vd)
        except (VariantError, TypeError, ValueError) as e:
            raise ScenarioError(f"battery {p}: variant {vname!r}: {e}") from None
    items = top.get("scenarios")
    if not isinstance(items, list) or not items:
        raise ScenarioError(f"battery {p}: `scenarios` must be a non-empty list")
    out: list[Scenario] = []
    seen: set[str] = set()
    for i, d in enumerate(items):
        try:
            s = scenario_from_dict(d, base_dir=p.parent, variants=shared)
            try:
                s.variant.validate(model)
            except VariantError as e:
                raise ScenarioError(f"scenario {s.name!r}: {e}") from None
        except ScenarioError as e:
            raise ScenarioError(f"battery {p}, scenario #{i}: {e}") from None
        if s.name in seen:
            raise ScenarioError(f"battery {p}: scenario {s.name!r} appears twice")
        seen.add(s.name)
        out.append(s)
    return out


def find_scenario(battery: Sequence[Scenario], name: str) -> Scenario:
    for s in battery:
        if s.name == name:
            return s
    raise ScenarioError(f"no scenario {name!r}; the battery has {[s.name for s in battery]}")
