"""Compare training arms (an A/B) by the evaluator's own reports, side by side.

    python -m reemc_train.evaluate.compare ARM=EVAL_DIR [ARM=EVAL_DIR ...] [--out FILE.md]
        [--baseline weights/reemc_walk_v1/eval]

Each EVAL_DIR is what `reemc-eval POLICY --box --out EVAL_DIR` wrote (box_report.json and
report.json). The table gives, per arm: the box's falls and tracking share, random command
sequences and pushes without a fall, the nominal targets met (DR off and on), the mean
forward speed at 1.0 and 0.5 m/s, with --baseline issue 22's release targets met against the
policy an arm would replace (`criteria.release_verdicts`), and how one-sided the policy is:
of the DR-on grid's commands whose left-right mirror (vx, -vy, -yaw) is a different grid
command, how many pass tracking where their mirror does not. Numbers only from the reports'
own rows; nothing is re-simulated here.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from reemc_train.evaluate import box_sweep
from reemc_train.evaluate.criteria import grid_pass, grid_row, release_verdicts, verdicts


def one_sided(grid: list[dict[str, Any]]) -> dict[str, Any]:
    """Grid commands that pass where their mirror fails (or the reverse), and the mean gap of
    the worst-axis tracking error between a command and its mirror. A symmetric robot asked a
    mirrored command should do equally well; a gap says the policy learned a side."""
    by_cmd = {tuple(round(c, 3) for c in r["command"]): r for r in grid}

    def worst(r: dict[str, Any]) -> float:
        return max(r["err_vx_full"], r["err_vy_full"], r["err_yaw_full"])

    pairs, gaps, lopsided = 0, [], []
    for (vx, vy, wz), r in sorted(by_cmd.items()):
        m = by_cmd.get((vx, round(-vy, 3) + 0.0, round(-wz, 3) + 0.0))
        if m is None or m is r or (vy, wz) < (-vy, -wz):
            continue  # no mirror on the grid, its own mirror, or counted from the other side
        pairs += 1
        gaps.append(abs(worst(r) - worst(m)))
        if grid_pass(r) != grid_pass(m):
            lopsided.append(r["command"] if not grid_pass(r) else m["command"])
    return {
        "pairs": pairs,
        "mean_gap": float(sum(gaps) / len(gaps)) if gaps else None,
        "one_sided": lopsided,
    }


def arm_row(name: str, eval_dir: Path, baseline: dict[str, Any] | None = None) -> dict[str, Any]:
    box = json.loads((eval_dir / "box_report.json").read_text())
    row: dict[str, Any] = {
        "arm": name,
        "box_runs": box["box"]["runs"],
        "box_falls": box["box"]["falls"],
        "box_fallen": box_sweep.fallen(box),
        "box_tracking_share": box["box"]["tracking_share"],
        "random_falls": box["random_commands"]["falls"],
        "push_falls": box["pushes"]["falls"],
        "pal_gains_falls": box.get("pal_gains", {}).get("falls"),  # reported since v2
    }
    rep_file = eval_dir / "report.json"
    if rep_file.exists():
        rep = json.loads(rep_file.read_text())
        v = verdicts(rep)
        row["targets_met"] = sum(ok for _, _, ok in v)
        row["targets"] = len(v)
        row["missed"] = [c for c, _, ok in v if not ok]
        for k in ("dr_off", "dr_on"):
            f = rep[k].get("forward_1ms") or {}
            row[f"{k}_vx_at_1ms"] = f.get("mean_vx")
            row[f"{k}_grid_tracking"] = rep[k].get("tracking_pass_share")
        half = grid_row(rep["dr_off"], (0.5, 0.0, 0.0))
        row["dr_off_vx_at_05ms"] = None if half is None else half["mean_vx"]
        if baseline is not None:
            rv = release_verdicts(rep, baseline)
            row["release_met"] = sum(ok for _, _, ok in rv)
            row["release"] = len(rv)
            row["release_missed"] = [c for c, _, ok in rv if not ok]
        row["dr_on_mirror"] = one_sided(rep["dr_on"]["grid"])
    return row


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| arm | box: no fall | box: tracking ≤ 0.15 | random commands: falls | pushes: falls "
        "| nominal targets met | release targets met | grid tracking DR off / on "
        "| vx at 1.0 / 0.5 m/s DR off | DR-on grid: one-sided pairs, mean gap |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        vx = r.get("dr_off_vx_at_1ms")
        vx5 = r.get("dr_off_vx_at_05ms")
        lines.append(
            f"| {r['arm']} | {r['box_runs'] - r['box_falls']} / {r['box_runs']} "
            f"| {r['box_tracking_share']:.1%} | {r['random_falls']} | {r['push_falls']} "
            f"| {r.get('targets_met', '–')} / {r.get('targets', '–')} "
            f"| {r.get('release_met', '–')} / {r.get('release', '–')} "
            f"| {_pct(r.get('dr_off_grid_tracking'))} / {_pct(r.get('dr_on_grid_tracking'))} "
            f"| {_speed(vx)} / {_speed(vx5)} | {_mirror(r.get('dr_on_mirror'))} |"
        )
    return head + "\n".join(lines) + "\n"


def _mirror(m: dict[str, Any] | None) -> str:
    if not m or not m["pairs"]:
        return "–"
    return f"{len(m['one_sided'])} / {m['pairs']}, {m['mean_gap']:.3f}"


def _speed(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{x:.0%}"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("arms", nargs="+", metavar="ARM=EVAL_DIR")
    p.add_argument("--out", type=Path, help="write the table (markdown) and a .json beside it")
    p.add_argument(
        "--baseline",
        type=Path,
        metavar="EVAL_DIR",
        help="the replaced policy's eval folder (report.json): count issue 22's release targets",
    )
    a = p.parse_args(argv)
    baseline = None
    if a.baseline:
        if not (a.baseline / "report.json").is_file():
            p.error(f"{a.baseline}: no report.json")
        baseline = json.loads((a.baseline / "report.json").read_text())
    rows = []
    for spec in a.arms:
        name, sep, d = spec.partition("=")
        if not sep:
            p.error(f"{spec!r}: expected ARM=EVAL_DIR")
        if not (Path(d) / "box_report.json").is_file():
            p.error(f"{d}: no box_report.json (run reemc-eval POLICY --box --out {d})")
        rows.append(arm_row(name, Path(d), baseline))
    md = table(rows)
    print(md)
    if a.out:
        a.out.write_text(md)
        a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
