"""`reemc-eval`: evaluate an exported policy in plain MuJoCo, from the exported files and MJCF.

    reemc-eval weights/reemc_walk_v2                  # full report into weights/reemc_walk_v2/eval/
    reemc-eval weights/reemc_walk_v2 --quick          # a few commands, no pictures
    reemc-eval weights/reemc_walk_v2 --box-only       # only the robustness box's sweep
    reemc-eval weights/reemc_walk_v2 --held-out 40 --contact-grid --only-these
                                                      # a fresh random draw of the box, and
                                                      # the 63-command self-contact check
    reemc-eval weights/reemc_walk_v2 --mjcf sim_bridge/sim_bridge/model/reemc.xml ...
                                                      # on another robot model than its own
    reemc-eval weights/reemc_walk_v2 --box --readme --compare weights/reemc_walk_v1/eval \
        --baseline weights/reemc_walk_v1/eval         # how v2 was shipped (its README)

The policy runs through `contract.Policy` (numpy, from policy.safetensors) — not through Brax —
and the observation through the MDP definition training used, built from the exported
provenance. Reports per command the mean tracking errors, falls (and which termination fired),
the share of time each foot's contact follows the clock, stance-foot slip and base height; a
standing-drift test; a lateral push test; all with domain randomisation off and then on; and
writes report.json, plots and a filmstrip.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from reemc_train.evaluate import box_sweep, held_out
from reemc_train.evaluate.criteria import release_verdicts, verdicts
from reemc_train.evaluate.judged import judged, repo_relative
from reemc_train.evaluate.report import write_readme, write_summary_into
from reemc_train.evaluate.rollout import Evaluator
from reemc_train.evaluate.suite import evaluate


def run_held_out(policy: Path, ev: Evaluator, out: Path, n: int, seed: int | None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rep = {**judged(policy, ev), **held_out.held_out(ev, n, seed)}
    (out / "held_out.json").write_text(json.dumps(rep, indent=1) + "\n")
    print(
        f"held-out draw: seed {rep['seed']} (drawn now unless given), {rep['runs']} random "
        f"points of the box: {rep['falls']} fell, {rep['runs_touched_itself']} touched "
        f"themselves; smallest leg distance {rep['min_leg_distance_m']:.3f} m"
    )
    return rep


def run_contact_grid(policy: Path, ev: Evaluator, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rep = {**judged(policy, ev), **held_out.contact_grid(ev)}
    (out / "contact_grid.json").write_text(json.dumps(rep, indent=1) + "\n")
    print(
        f"contact grid: {rep['runs']} commands x {rep['episode_s']:g} s: "
        f"{rep['runs_leg_contact']} with a left-right leg contact, {rep['runs_feet_crossed']} "
        f"with the soles crossed, {rep['falls']} fell; smallest leg distance "
        f"{rep['min_leg_distance_m']:.3f} m, smallest sole separation "
        f"{rep['min_sole_lateral_m']:.3f} m"
    )
    return rep


def run_box(policy: Path, out: Path, quick: bool, pictures: bool, ev: Evaluator) -> dict:
    """The box's sweep into <out>/box_report.json (and heatmaps), its verdicts printed."""
    out.mkdir(parents=True, exist_ok=True)
    rep = {**judged(policy, ev), **box_sweep.sweep(ev, quick=quick)}
    (out / "box_report.json").write_text(json.dumps(rep, indent=1) + "\n")
    if pictures:
        box_sweep.plot_heatmaps(rep, out)
    for crit, got, ok in rep["verdicts"]:
        print(f"  [{'met' if ok else 'MISSED'}] {crit}: {got}")
    for name, groups in (
        ("box", box_sweep.BOX_GROUPS),
        ("random", ("random",)),
        ("pushes", ("push",)),
    ):
        fell = box_sweep.fallen(rep, groups)
        if fell:
            print(f"  {name}: fell: {'; '.join(fell[:20])}")
    return rep


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("policy", type=Path)
    p.add_argument("--out", type=Path, help="default: <policy>/eval")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--no-pictures", action="store_true")
    p.add_argument("--readme", action="store_true", help="write <policy>/README.md from the report")
    p.add_argument(
        "--summary-into",
        type=Path,
        metavar="README",
        help="replace the policy-summary block of this README (the project's) from the report",
    )
    p.add_argument(
        "--from-report",
        action="store_true",
        help="reuse <out>/report.json instead of evaluating again (README and summary only)",
    )
    p.add_argument(
        "--box",
        action="store_true",
        help="also sweep the robustness box (sim_bridge/box.py): box_report.json, heatmaps",
    )
    p.add_argument("--box-only", action="store_true", help="only the robustness box's sweep")
    p.add_argument(
        "--compare",
        type=Path,
        metavar="EVAL_DIR",
        help="with --readme: another policy's eval folder, side by side (and, without"
        " --baseline, the one the README's release targets are judged against)",
    )
    p.add_argument(
        "--baseline",
        type=Path,
        metavar="EVAL_DIR",
        help="the policy this one would replace (its report.json): also judge issue 22's release"
        " targets (forward speed at 1.0 and 0.5 m/s, grid tracking no worse than it), printed"
        " and, with --readme, in the README",
    )
    p.add_argument(
        "--mjcf",
        type=Path,
        help="run the physics on this model instead of the one the contract names (its hash "
        "is then not checked; every report says cross_model)",
    )
    p.add_argument(
        "--held-out",
        type=int,
        metavar="N",
        help="also N random points of the box, seeded now (held_out.json): never used to choose",
    )
    p.add_argument("--seed", type=int, help="the held-out draw's seed (default: drawn now)")
    p.add_argument(
        "--contact-grid",
        action="store_true",
        help="also the 63-command self-contact check (contact_grid.json)",
    )
    p.add_argument(
        "--only-these",
        action="store_true",
        help="run only --box / --held-out / --contact-grid, not the nominal report",
    )
    a = p.parse_args(argv)
    out = a.out or a.policy / "eval"
    if a.baseline and not (a.baseline / "report.json").is_file():
        p.error(f"{a.baseline}: no report.json (run reemc-eval on the baseline policy first)")
    ev = Evaluator(a.policy, a.mjcf)
    if ev.cross_model:
        print(f"cross-model: {a.policy} runs on {repo_relative(ev.mjcf)}, not its own model")
    if a.box or a.box_only:
        run_box(a.policy, out, a.quick, not a.no_pictures, ev)
        if a.box_only:
            return
    if a.held_out:
        run_held_out(a.policy, ev, out, a.held_out, a.seed)
    if a.contact_grid:
        run_contact_grid(a.policy, ev, out)
    if a.only_these:
        return
    if a.from_report:
        rep = json.loads((out / "report.json").read_text())
    else:
        rep = evaluate(a.policy, out, a.quick, not a.no_pictures, ev)
    if a.readme:
        write_readme(a.policy, rep, out, a.compare, a.baseline)
    if a.summary_into:
        write_summary_into(a.summary_into, a.policy, rep)
    for k in ("dr_off", "dr_on"):
        r = rep[k]
        f = r["forward_1ms"]
        print(
            f"{k}: no-fall {r['no_fall_share']:.0%}, tracking pass {r['tracking_pass_share']:.0%}"
            + (f", 1.0 m/s: err_vx over 20 s {f['err_vx_full']:.3f} fell {f['fell']}" if f else "")
            + (
                f", push survival {r['push_50N_0.2s']['survival_share']:.0%}"
                if "push_50N_0.2s" in r
                else ""
            )
        )
    for crit, got, ok in verdicts(rep):
        print(f"  [{'met' if ok else 'MISSED'}] {crit}: {got}")
    if a.baseline:
        print(f"release targets against {a.baseline}:")
        base = json.loads((a.baseline / "report.json").read_text())
        for crit, got, ok in release_verdicts(rep, base):
            print(f"  [{'met' if ok else 'MISSED'}] {crit}: {got}")
