"""Each identified value against its range in the robustness box (`sim_bridge.box`), and the
preflight battery's variant nearest to the identified point."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from sim_bridge import box

DEFAULT_BATTERY = Path(box.__file__).parent / "batteries" / "default.yaml"


@dataclass(frozen=True)
class Row:
    quantity: str
    value: float
    sigma: float
    lo: float
    hi: float
    unit: str

    @property
    def inside(self) -> bool:
        return self.lo - 1e-12 <= self.value <= self.hi + 1e-12

    @property
    def surely_inside(self) -> bool:
        """Inside by more than 2 sigma."""
        return self.lo <= self.value - 2 * self.sigma and self.value + 2 * self.sigma <= self.hi


def rows(ident: dict[str, Any], control_period_s: float) -> list[Row]:
    """The box rows the identification speaks to (values that were identified)."""
    out: list[Row] = []
    lat = box.AXIS["latency_periods"]
    if ident.get("latency_s") is not None:
        out.append(
            Row(
                "latency",
                ident["latency_s"] * 1000,
                ident["latency_sigma_s"] * 1000,
                lat.lo * control_period_s * 1000,
                lat.hi * control_period_s * 1000,
                "ms",
            )
        )
    for k in ("kp_scale", "kd_scale"):
        if ident.get(k) is not None:
            a = box.AXIS[k]
            out.append(Row(k, ident[k], ident[f"{k}_sigma"], a.lo, a.hi, "x"))
    err = ident.get("imu_mount_error_deg")
    if err is not None:
        for i, k in enumerate(("imu_roll_deg", "imu_pitch_deg")):
            a = box.AXIS[k]
            out.append(
                Row(
                    f"IMU mount {k[4:-4]} error",
                    err[i],
                    ident["imu_sigma_deg"][i],
                    a.lo,
                    a.hi,
                    "deg",
                )
            )
    return out


def nearest_preflight(
    ident: dict[str, Any], control_period_s: float, battery: Path = DEFAULT_BATTERY
) -> tuple[str, float] | None:
    """The battery variant nearest the identified point, each axis in units of its box range
    (axes not identified do not count)."""
    try:
        variants = yaml.safe_load(battery.read_text()).get("variants", {})
    except (OSError, yaml.YAMLError, AttributeError):
        return None
    point: dict[str, float] = {}
    if ident.get("latency_s") is not None:
        point["latency_periods"] = ident["latency_s"] / control_period_s
    for k in ("kp_scale", "kd_scale"):
        if ident.get(k) is not None:
            point[k] = ident[k]
    err = ident.get("imu_mount_error_deg")
    if err is not None:
        point["imu_roll_deg"], point["imu_pitch_deg"] = err[0], err[1]
    if not point:
        return None
    best: tuple[str, float] | None = None
    for name, v in variants.items():
        rpy = v.get("imu_rpy_deg", [0.0, 0.0, 0.0])
        have = {
            "latency_periods": float(v.get("latency_periods", 0.0)),
            "kp_scale": float(v.get("kp_scale", 1.0)),
            "kd_scale": float(v.get("kd_scale", 1.0)),
            "imu_roll_deg": float(rpy[0]),
            "imu_pitch_deg": float(rpy[1]),
        }
        d = math.sqrt(
            sum(((point[k] - have[k]) / (box.AXIS[k].hi - box.AXIS[k].lo)) ** 2 for k in point)
        )
        if best is None or d < best[1]:
            best = (str(name), d)
    return best


def meaning(r: Row) -> str:
    if not r.inside:
        return {
            "latency": "outside: the policy was only checked up to this latency; shorten the "
            "path (fewer bridged topics, ros1_bridge on the robot's host, pin the node) before "
            "walking",
            "kp_scale": "outside: the servos are not the ones the policy was trained on; set the "
            "drives' position gains to the contract's kp (docs/DEPLOYING.md §3)",
            "kd_scale": "outside: set the drives' damping to the contract's kd "
            "(docs/DEPLOYING.md §3)",
        }.get(
            r.quantity,
            "outside: correct the node's imu_mount with the identified mount (or re-seat the "
            "IMU) before walking",
        )
    if not r.surely_inside:
        return "inside, but within 2 sigma of the edge: treat as at the edge of what was checked"
    return "inside: covered by the preflight's box"
