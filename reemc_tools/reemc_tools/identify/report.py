"""Write `identification.json`, `report.md` and the plots into the output folder."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from reemc_tools.identify import verdict
from reemc_tools.identify.replay import Replay, ServoParams


def plot_fit(replay: Replay, before: ServoParams, after: ServoParams, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meas = replay.measured()
    sim_b, sim_a = replay.simulate([before, after])
    t = replay.sample_times()
    w = replay.windows[min(1, len(replay.windows) - 1)]
    n0 = sum(x.i1 - x.first + 1 for x in replay.windows[: replay.windows.index(w)])
    sl = slice(n0, n0 + w.i1 - w.first + 1)
    names = replay.joint_names
    fig, axes = plt.subplots(4, 3, figsize=(13, 10), sharex=True)
    for j, ax in enumerate(axes.ravel()[: len(names)]):
        ax.plot(t[sl], meas[sl, j], "k.", ms=2, label="measured")
        ax.plot(t[sl], sim_b[sl, j], "C1-", lw=1, label="simulated, nominal")
        ax.plot(t[sl], sim_a[sl, j], "C0-", lw=1, label="simulated, fitted")
        ax.set_title(names[j], fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("joint positions (rad) over one replay window: before and after the fit")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write(out: Path, ident: dict[str, Any], control_period_s: float, plots: list[str]) -> None:
    """Writes into `out` (which the caller made fresh): the JSON, then the report."""
    (out / "identification.json").write_text(json.dumps(ident, indent=1, sort_keys=True))
    rows = verdict.rows(ident, control_period_s)
    lines = ["# Identification: where in the robustness box is this robot?", ""]
    outside = [r for r in rows if not r.inside]
    if not rows:
        lines.append("**Nothing identified.**")
    elif outside:
        lines.append(
            f"**OUTSIDE the box on {len(outside)} of {len(rows)} values** "
            f"({', '.join(r.quantity for r in outside)}): the preflight's GO does not cover this "
            "robot until they are brought inside."
        )
    else:
        lines.append(
            f"**Inside the box on all {len(rows)} identified values**: the preflight's verdict "
            "for the shipped policy applies to this robot."
        )
    lines += ["", "| quantity | identified | 1 sigma | box | verdict |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r.quantity} | {r.value:.3f} {r.unit} | {r.sigma:.3f} | {r.lo:g} … {r.hi:g} | "
            f"{verdict.meaning(r)} |"
        )
    near = verdict.nearest_preflight(ident, control_period_s)
    if near is not None:
        lines += [
            "",
            f"Nearest preflight variant (`sim_bridge/batteries/default.yaml`): `{near[0]}` "
            f"(distance {near[1]:.2f} box widths); read its rows in the preflight report.",
        ]
    lines += ["", "## How each value was found", ""]
    for k in ("servo_method", "imu_method"):
        if ident.get(k):
            lines.append(f"- {ident[k]}")
    if ident.get("imu_rpy_deg") is not None:
        r, p, y = ident["imu_rpy_deg"]
        lines.append(
            f"- IMU frame in base_link (rpy, deg): roll {r:.3f}, pitch {p:.3f}, yaw "
            f"{'not observable (held at the configured value)' if y is None else f'{y:.3f}'}; "
            f"configured mount {ident.get('configured_imu_rpy_deg')}"
        )
    jk = ident.get("joint_kp_scale") or {}
    if jk:
        lines += [
            "",
            "Per joint (scale = global x factor; '-' where the data does not pin it):",
            "",
        ]
        lines += ["| joint | kp scale | kd scale | rms after fit (rad) |", "|---|---|---|---|"]
        for n in jk:
            ok = ident["joint_supported"][n]
            kp = f"{jk[n]:.3f} ± {ident['joint_kp_sigma'][n]:.3f}" if ok else "-"
            kd = (
                f"{ident['joint_kd_scale'][n]:.3f} ± {ident['joint_kd_sigma'][n]:.3f}"
                if ok
                else "-"
            )
            lines.append(f"| {n} | {kp} | {kd} | {ident['rms_per_joint_rad'][n]:.4f} |")
    if ident.get("rms_before_rad") is not None:
        lines += [
            "",
            f"Joint position rms, simulated against measured: {ident['rms_before_rad']:.4f} rad "
            f"with the nominal model, {ident['rms_after_rad']:.4f} rad after the fit "
            f"({ident['n_windows']} windows).",
        ]
    for p in plots:
        lines += ["", f"![{p}]({p})"]
    if ident.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {n}" for n in ident["notes"]]
    (out / "report.md").write_text("\n".join(lines) + "\n")


def finite_or_none(x: float) -> float | None:
    return x if isinstance(x, float) and math.isfinite(x) else None


def as_float(x: Any) -> float:
    return float(np.asarray(x))
