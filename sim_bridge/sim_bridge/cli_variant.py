"""The bridge's command-line options for a robot variant and a scenario (`sim_bridge.cli`).

`--variant FILE` (YAML) is the base, `--scenario BATTERY --scenario-name NAME` replaces it by
that scenario's variant, and each single option (`--payload-kg`, `--kp-scale`, ...) overrides
one field on top. Pure: argparse in, `Variant` out.

Nothing here imports mujoco at import time: the CLI sets MUJOCO_GL (for --record) after
building its parser, and mujoco picks its GL backend when first imported.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_bridge.variant import Variant


def _floats(n: int) -> Any:
    def parse(text: str) -> tuple[float, ...]:
        parts = [x.strip() for x in text.split(",")]
        if len(parts) != n:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {n} comma-separated numbers")
        try:
            return tuple(float(x) for x in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: not numbers") from None

    return parse


def _named(n_values: int) -> Any:
    """`name=v[:v2],...` -> ((name, v[, v2]), ...)."""

    def parse(text: str) -> tuple[tuple[Any, ...], ...]:
        out = []
        for item in filter(None, (x.strip() for x in text.split(","))):
            if "=" not in item:
                raise argparse.ArgumentTypeError(f"{item!r}: expected name=value")
            k, v = item.split("=", 1)
            vals = v.split(":")
            if len(vals) != n_values:
                raise argparse.ArgumentTypeError(f"{item!r}: expected {n_values} value(s)")
            try:
                out.append((k.strip(), *(float(x) for x in vals)))
            except ValueError:
                raise argparse.ArgumentTypeError(f"{item!r}: not a number") from None
        return tuple(out)

    return parse


#: option -> (Variant field, argparse kwargs)
_OPTIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "--payload-kg": ("payload_kg", {"type": float, "metavar": "KG"}),
    "--payload-body": ("payload_body", {"metavar": "BODY", "help": "default base_link"}),
    "--mass-scale": ("mass_scale", {"type": float, "metavar": "X", "help": "every body"}),
    "--body-mass-scale": ("body_mass_scale", {"type": _named(1), "metavar": "BODY=X,..."}),
    "--kp-scale": ("kp_scale", {"type": float, "metavar": "X", "help": "every leg servo"}),
    "--kd-scale": ("kd_scale", {"type": float, "metavar": "X"}),
    "--joint-gain-scale": (
        "joint_gain_scale",
        {"type": _named(2), "metavar": "J=KPX:KDX,...", "help": "per joint, on top"},
    ),
    "--gains": (
        "gains",
        {"type": _floats(2), "metavar": "KP,KD", "help": "every leg joint, e.g. PAL's 3000,10"},
    ),
    "--effort-limits": (
        "effort_limits",
        {"metavar": "SET", "help": "named limit set: mjcf (default) or urdf (box.py)"},
    ),
    "--effort-blend": (
        "effort_blend",
        {"type": float, "metavar": "T", "help": "per joint URDF + T (MJCF - URDF)"},
    ),
    "--effort-scale": ("effort_scale", {"type": float, "metavar": "X"}),
    "--imu-rpy-deg": (
        "imu_rpy_deg",
        {"type": _floats(3), "metavar": "R,P,Y", "help": "IMU mounting rotation in base_link"},
    ),
    "--gyro-bias": ("gyro_bias", {"type": _floats(3), "metavar": "X,Y,Z", "help": "rad/s"}),
    "--accel-bias": ("accel_bias", {"type": _floats(3), "metavar": "X,Y,Z", "help": "m/s^2"}),
    "--latency-periods": (
        "latency_periods",
        {"type": float, "metavar": "N", "help": "sensor -> target latency in control periods"},
    ),
    "--noise-scale": (
        "noise_scale",
        {"type": float, "metavar": "X", "help": "x the training sensor noise (box.py)"},
    ),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "robot variant (a robot that differs from the MJCF; sim_bridge/variant.py)"
    )
    g.add_argument("--variant", type=Path, default=None, metavar="FILE.yaml")
    for opt, (_, kw) in _OPTIONS.items():
        g.add_argument(opt, default=None, **kw)
    g = p.add_argument_group("scenario (sim_bridge/scenario.py; implies --lockstep)")
    g.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="BATTERY.yaml",
        help="play a scenario of this battery: its variant, pushes, faults and /cmd_vel script "
        "(needs --policy for the command ranges)",
    )
    g.add_argument("--scenario-name", default=None, metavar="NAME")


def variant_from_args(args: argparse.Namespace, base: Variant | None = None) -> Variant:
    """`base` (a scenario's variant), else `--variant`, else nominal; then each single option,
    the old `--friction` and `--joint-offset` included (so the published variant is the whole
    robot). Raises VariantError."""
    from sim_bridge.variant import Variant, VariantError

    v = base if base is not None else Variant.load(args.variant) if args.variant else Variant()
    kw: dict[str, Any] = {}
    for opt, (field, _) in _OPTIONS.items():
        val = getattr(args, opt[2:].replace("-", "_"))
        if val is not None:
            kw[field] = val
    if getattr(args, "friction", None) is not None:
        kw["friction"] = args.friction
    offsets = getattr(args, "joint_offset", None)
    if offsets:
        merged = dict(v.encoder_offsets)
        for j, off in offsets.items():
            merged[j] = merged.get(j, 0.0) + off
        kw["encoder_offsets"] = tuple(merged.items())
    if not kw:
        return v
    if v.name == "nominal":  # the nominal robot no more
        kw["name"] = "custom"
    try:
        return dataclasses.replace(v, **kw)
    except (TypeError, ValueError) as e:
        raise VariantError(f"command-line variant options: {e}") from None
