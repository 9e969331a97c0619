"""Pictures and words from a report: tracking and contact plots, the filmstrip, the policy's
README and the project README's summary block."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from PIL import Image
from sim_bridge import box

from reemc_train.evaluate import box_sweep
from reemc_train.evaluate.criteria import release_verdicts, verdicts
from reemc_train.evaluate.metrics import SETTLE_S
from reemc_train.evaluate.rollout import Evaluator, Trace
from reemc_train.export import REPO_ROOT

matplotlib.use("Agg")  # offscreen; before pyplot
import matplotlib.pyplot as plt  # noqa: E402


def plot_tracking(report: dict[str, Any], traces: dict[str, Trace], out: Path) -> None:
    rows = report["dr_off"]["grid"]
    fig, ax = plt.subplots(1, 4, figsize=(17, 4))
    for i, (name, lim) in enumerate(
        (("vx", (-0.4, 1.1)), ("vy", (-0.4, 0.4)), ("yaw", (-0.6, 0.6)))
    ):
        c = [r["command"][i] for r in rows]
        m = [r[f"mean_{name}"] for r in rows]
        col = ["tab:red" if r["fell"] else "tab:blue" for r in rows]
        ax[i].scatter(c, m, c=col, alpha=0.7)
        ax[i].plot(lim, lim, "k--", lw=0.8)
        ax[i].set_xlabel(f"commanded {name}")
        ax[i].set_ylabel(f"measured {name} (mean after {SETTLE_S:.0f} s)")
        ax[i].grid(alpha=0.3)
    tr = traces.get(str((1.0, 0.0, 0.0)))
    if tr is not None:
        t, v, c = np.asarray(tr.t), np.asarray(tr.vel), np.asarray(tr.cmd)
        ax[3].plot(t, v[:, 0], label="measured vx")
        ax[3].plot(t, c[:, 0], "k--", label="commanded vx")
        ax[3].set_xlabel("t (s)")
        ax[3].set_ylabel("m/s")
        ax[3].legend()
        ax[3].grid(alpha=0.3)
        ax[3].set_title("forward 1.0 m/s")
    fig.suptitle("velocity tracking, plain MuJoCo, DR off (red: fell)")
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=90)
    plt.close(fig)


def plot_contact_schedule(tr: Trace, path: Path, seconds: float = 4.0) -> None:
    """Measured foot contact against the clock's stance/swing schedule (cf. the paper's gait
    phase figure)."""
    t = np.asarray(tr.t)
    sel = (t >= SETTLE_S) & (t < SETTLE_S + seconds)
    contact, stance = np.asarray(tr.contact)[sel], np.asarray(tr.stance)[sel]
    fig, ax = plt.subplots(2, 1, figsize=(10, 3.5), sharex=True)
    for i, foot in enumerate(("left", "right")):
        ax[i].fill_between(t[sel], 0, stance[:, i], step="post", alpha=0.3, label="clock: stance")
        ax[i].step(t[sel], contact[:, i] * 0.9, where="post", color="k", label="measured contact")
        ax[i].set_ylabel(foot)
        ax[i].set_yticks([])
    ax[0].legend(loc="upper right", fontsize=7)
    ax[1].set_xlabel("t (s)")
    fig.suptitle(f"foot contact vs gait clock, command {tr.cmd[0]}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def filmstrip(ev: Evaluator, path: Path, n: int = 6) -> None:
    """REEM-C walking at 1.0 m/s (the paper's Fig. 2), offscreen."""
    frames: list[np.ndarray] = []
    ev.run((1.0, 0.0, 0.0), 4.0 + n * 0.4, frames=frames, frame_every=20)
    frames = frames[-n:]
    if not frames:
        return
    strip = np.concatenate(frames, axis=1)
    Image.fromarray(strip).save(path)


def write_readme(
    policy_dir: Path,
    rep: dict[str, Any],
    eval_dir: Path,
    compare: Path | None = None,
    baseline: Path | None = None,
) -> None:
    """The policy's README: how it was made and how well it walks, from provenance and report.
    `compare`: another policy's eval folder, side by side; `baseline`: the eval folder of the
    policy this one would replace, against which the release targets are judged (the compared
    one when not given)."""
    prov = json.loads((policy_dir / "provenance.json").read_text())
    meta = json.loads((policy_dir / "policy.json").read_text())
    env = prov["env_config"]
    dr = env["dr"]
    rel = eval_dir.relative_to(policy_dir) if eval_dir.is_relative_to(policy_dir) else eval_dir
    hours = prov.get("wall_time_s", 0) / 3600
    lines = [
        f"# {meta['name']}",
        "",
        "A REEM-C velocity-walking policy in the project's contract format (docs/CONTRACT.md).",
        "",
        "## How it was made",
        "",
        f"- Brax PPO ({prov.get('backend')} physics backend), {prov.get('env_steps', 0):,} env"
        f" steps, {prov.get('num_envs')} parallel envs, {hours:.2f} h wall time on"
        f" {prov.get('hardware')}.",
        f"- Source run `{prov.get('source_run')}`, git commit `{prov.get('git_commit')}`.",
        f"- Gait clock: double support {meta['gait_clock']['double_support_s']} s, single support"
        f" {meta['gait_clock']['single_support_s']} s (cycle {meta['gait_clock']['cycle_s']} s).",
        f"- Domain randomisation during training: {'on' if dr['enabled'] else 'off'}"
        f" (friction {_g(dr['friction'])}, link masses x{_g(dr['mass_scale'])}, payload"
        f" {_g(dr['base_mass_add_kg'])} kg, kp x{_g(dr['kp_scale'])},"
        f" kd x{_g(dr['kd_scale'])},"
        f" latency {_g(dr['latency_substeps'])} x 5 ms, pushes {_g(dr['push_velocity'])} m/s"
        f" every {_g(dr['push_interval_s'])} s, sensor noise)." + _box_dr_words(env),
        "- Reward weights at export: "
        + ", ".join(f"{k} {v:g}" for k, v in prov["reward_weights"].items())
        + ".",
    ]
    lines += _changes_section(prov.get("changes", []))
    if (policy_dir / "learning_curves.png").exists():
        lines += [
            "",
            "Learning curves (the run's `metrics.csv` up to this checkpoint):",
            "",
            "![learning curves](learning_curves.png)",
        ]
    ab = _ab_summary(prov)
    if ab:
        lines += ["", "## How its training was chosen: the A/B runs", "", ab.strip()]
    lines += [
        "",
        "## How well it walks",
        "",
        "Plain MuJoCo (not MJX), from the exported files only (`reemc-eval`), domain randomisation"
        " off and then on (one physics draw per command: friction, masses, payload, gains, latency,"
        " sensor noise). Each command is held for 20 s from the standing keyframe. Tracking error"
        " is the mean over every 20 ms tick of |commanded - measured| (heading-frame vx, vy; world"
        " yaw rate), so the sway within a step counts; the grid and forward criteria use the whole"
        " 20 s. A fall is any training termination (base below"
        f" {env['min_base_height']} m, tilt over {env['max_tilt_rad']} rad, a joint"
        f" {env['joint_limit_margin']} rad past its limit, feet crossed: soles closer than"
        f" {env['min_feet_distance']} m sideways while they overlap fore-aft;"
        " evaluations before 2026-12-24 counted the sideways distance alone,"
        " which a diagonal walk's staggered feet undercut). The gait is judged over the grid's"
        " walking commands that did not fall; slip is the mean horizontal speed of the sole at its"
        " floor contact points while the foot carries more than 5 % of body weight (report.json"
        " also has `stance_site_speed_m_s`, the sole site's speed, which also counts the foot"
        " rolling over toe or heel). Pushes: both sides at 10 points of the gait cycle.",
        "",
    ]
    theirs: dict[str, tuple[str, bool]] = {}
    base: dict[str, Any] | None = None
    if compare is not None and (compare / "report.json").exists():
        base = json.loads((compare / "report.json").read_text())
        theirs = {c: (g, o) for c, g, o in verdicts(base)}
        lines += [
            f"| criterion | measured | | {compare.parent.name} |",
            "|---|---|---|---|",
        ]
    else:
        lines += ["| criterion | measured | |", "|---|---|---|"]
    for crit, got, ok in verdicts(rep):
        row = f"| {crit} | {got} | {'met' if ok else '**missed**'} |"
        if theirs:
            g, o = theirs.get(crit, ("-", False))
            row += f" {g} ({'met' if o else 'missed'}) |"
        lines.append(row)
    release_base = base
    if baseline is not None and (baseline / "report.json").exists():
        release_base = json.loads((baseline / "report.json").read_text())
    if release_base is not None:
        # a successor's release targets (issue 22), judged against the policy it would replace
        for crit, got, ok in release_verdicts(rep, release_base):
            lines.append(
                f"| {crit} | {got} | {'met' if ok else '**missed**'} |" + (" – |" if theirs else "")
            )
    for key, label in (("dr_off", "DR off"), ("dr_on", "DR on")):
        lines += [
            "",
            f"Per command ({label}): mean measured after the first {SETTLE_S:.0f} s, errors over"
            " the whole 20 s.",
            "",
            "| vx, vy, yaw | measured vx, vy, yaw | err vx, vy, yaw | slip m/s | fell |",
            "|---|---|---|---|---|",
        ]
        for r in rep[key]["grid"]:
            c = ", ".join(f"{x:+.1f}" for x in r["command"])
            m = f"{r['mean_vx']:+.2f}, {r['mean_vy']:+.2f}, {r['mean_yaw']:+.2f}"
            e = f"{r['err_vx_full']:.2f}, {r['err_vy_full']:.2f}, {r['err_yaw_full']:.2f}"
            why = ", ".join(r.get("fall_reasons", []))
            fell = f"yes at {r['fall_time_s']:.1f} s ({why})" if r["fell"] else "no"
            lines.append(f"| {c} | {m} | {e} | {r['stance_slip_m_s']:.2f} | {fell} |")
    lines += [
        "",
        f"![tracking]({rel}/tracking.png)",
        "",
        f"![contact schedule]({rel}/contact_schedule.png)",
        "",
        f"![filmstrip]({rel}/filmstrip.png)",
        "",
        "Full numbers: `" + str(rel / "report.json") + "`.",
        "",
    ]
    lines += box_section(eval_dir, rel, compare)
    lines += preflight_section(policy_dir / "preflight")
    (policy_dir / "README.md").write_text("\n".join(lines))


def preflight_section(pre: Path) -> list[str]:
    """The preflight committed with the policy (`launch_scripts/preflight --out`), when there
    is one: its verdict and figures, from its own report.json."""
    f = pre / "report.json"
    if not f.is_file():
        return []
    r = json.loads(f.read_text())
    falls, not_tracking = r["falls"], r["not_tracking"]
    return [
        "",
        "## Preflight",
        "",
        f"`launch_scripts/preflight --policy {r['policy']}` (the default battery over DDS, each"
        f" scenario in its own network namespace): **{r['verdict']}**. {r['runs']} scenarios,"
        f" {len(falls)} fell{(': ' + ', '.join(map(str, falls))) if falls else ''},"
        f" {len(r['errors'])} broken, {r['tracking_share']:.0%} tracked within 0.15"
        f"{(' (not: ' + ', '.join(map(str, not_tracking)) + ')') if not_tracking else ''};"
        f" {r['wall_s']:.0f} s on {r['cpu_count']} cores, {r['jobs']} at a time, started"
        f" {r['started']} at commit `{r['git_commit']}`. Report: `preflight/report.md`.",
        "",
        "![preflight: every scenario](preflight/heatmap_overview.png)",
        "",
    ]


def _g(x: Any) -> str:
    """A number or a range as written by a person: 0.55, not 0.5499999999999999."""
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_g(v) for v in x) + "]"
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _changes_section(changes: list[dict[str, Any]]) -> list[str]:
    """Every entry of the run's changes.json once (a change logged by both arms of an A/B, or
    twice at a restart, is shown once), in order: what changed, or what was decided, and why."""
    rows, seen = [], set()
    for c in changes:
        what = {**c.get("reward_weights", {}), **c.get("env", {}), **c.get("dr", {})}
        key = (c["at_env_steps"], c.get("note"), c.get("choice"), json.dumps(what, sort_keys=True))
        if key in seen:
            continue
        seen.add(key)
        if c.get("choice"):
            kind = f"decided: {c['choice']}"
        elif what:
            kind = ", ".join(f"{k} {_g(old)} → {_g(new)}" for k, (old, new) in what.items())
        else:
            kind = "–"
        rows.append(f"| {c['at_env_steps']:,} | {_cell(kind)} | {_cell(c.get('note', ''))} |")
    if not rows:
        return []
    return [
        "",
        "Every configuration change and decision of the run (its `changes.json`, with the"
        " evidence each decision was taken on):",
        "",
        "| at env steps | change | why |",
        "|---|---|---|",
        *rows,
    ]


def _ab_summary(prov: dict[str, Any]) -> str | None:
    """The run's own A/B summary (`AB.md` in the source run folder, or in the run a release
    checkpoint was taken from: its parent), when it keeps one."""
    src = prov.get("source_run")
    if not src:
        return None
    run = Path(src)
    if not run.is_absolute():
        run = REPO_ROOT / run  # the exporter records the run as given, from the repository
    for f in (run / "AB.md", run.parent / "AB.md"):
        if f.is_file():
            return f.read_text()
    return None


def _box_dr_words(env: dict[str, Any]) -> str:
    """Training's own box-shaped randomisation, and the box the policy is judged on, each under
    its own name (training draws a margin beyond the box; the two differ on purpose)."""
    dr = env["dr"]
    if dr.get("whole_mass_kg") is None:
        return ""
    change = env.get("cmd_change_s")
    draw = dr.get("box_draw", "independent")
    if draw in ("mixture", "adr"):
        w = dr.get("box_mixture", (0.2, 0.4, 0.3, 0.1))
        how = (
            f" drawn as a `{draw}` of scenarios shaped like the box's questions (nominal, one axis"
            f" far, half corner, inner: weights {_g(w)}; `reemc_train/box_draw.py`)"
        )
    else:
        how = (
            f" each axis drawn from its whole range with probability"
            f" {dr.get('box_full_prob', 1.0)}, else from its inner {dr.get('box_inner', 0.5):.0%}"
        )
    drive = [
        f"{label} {_g(dr[k])}"
        for k, label in (
            ("joint_damping_scale", "joint damping x"),
            ("armature_scale", "armature x"),
            ("frictionloss_nm", "friction loss (N m)"),
        )
        if dr.get(k) is not None
    ]
    enc = dr.get("encoder_offset_rad", 0.0)
    return (
        f" Training's box-shaped draw (its own ranges, wider than the box): whole-robot mass"
        f" {_g(dr['whole_mass_kg'])} kg, effort limits {_g(dr['effort_blend'])} of the way from"
        f" the URDF's to the MJCF's, IMU mounted up to {_g(dr['imu_tilt_deg'])} deg off in roll"
        f" and pitch, sensor noise x{_g(dr['noise_scale'])}"
        + (f", {', '.join(drive)}" if drive else "")
        + (f", encoder offsets up to {_g(enc)} rad per joint" if enc else "")
        + f";{how}"
        + (f"; commands changing every {change[0]:g}-{change[1]:g} s." if change else ".")
        + " The robustness box as `sim_bridge/box.py` defines it now (the box section below has"
        " the axes this policy's sweep covered): "
        + ", ".join(f"{a.name} {_g(a.lo)}..{_g(a.hi)} {a.unit}" for a in box.AXES)
        + "."
    )


def box_section(eval_dir: Path, rel: Path, compare: Path | None) -> list[str]:
    """The robustness box's verdicts and heatmaps, and a side-by-side with another policy's
    (`compare`: its eval folder) where both were swept."""
    here = eval_dir / "box_report.json"
    if not here.exists():
        return []
    rep = json.loads(here.read_text())
    other = None
    if compare is not None and (compare / "box_report.json").exists():
        other = json.loads((compare / "box_report.json").read_text())
    lines = [
        "## The robustness box",
        "",
        "Plain MuJoCo, DR off otherwise (`reemc-eval --box`): every axis of sim_bridge/box.py at"
        " five points from one extreme to the other, 16 corners with every axis half-way to an"
        " extreme (an orthogonal array), each over 12 commands across the ranges, 12 s each;"
        " 20 command sequences changing every 1-2 s for 20 s; pushes of 0.2 s from 8"
        " directions at 100 and 200 N while walking 0.5 m/s. Tracking: the worst axis's mean"
        " error after 2 s.",
        "",
        "| criterion | this policy |" + (" compared |" if other else ""),
        "|---|---|" + ("---|" if other else ""),
    ]
    theirs = {c: (g, ok) for c, g, ok in other["verdicts"]} if other else {}
    for crit, got, ok in rep["verdicts"]:
        row = f"| {crit} | {got} ({'met' if ok else '**missed**'}) |"
        if other:
            g, o = theirs.get(crit, ("-", False))
            row += f" {g} ({'met' if o else 'missed'}) |"
        lines.append(row)
    pal = rep.get("pal_gains")
    if pal:
        lines += [
            "",
            f"Reported, not required: PAL's gains (kp {box.PAL_KP:g}, kd {box.PAL_KD:g} on every"
            f" leg joint): {pal['falls']} falls in {pal['runs']} commands, tracking within"
            f" 0.15 on {pal['tracking_share']:.0%}.",
        ]
    fell = box_sweep.fallen(rep)
    if fell:
        more = f" and {len(fell) - 40} more" if len(fell) > 40 else ""
        lines += ["", "Fell: " + ", ".join(f"`{f}`" for f in fell[:40]) + more + "."]
    lines += ["", f"![box heatmaps]({rel}/box_heatmaps.png)", ""]
    return lines


SUMMARY_START = "<!-- policy-summary:start (written by reemc-eval --summary-into) -->"


SUMMARY_END = "<!-- policy-summary:end -->"


def summary_markdown(policy_dir: Path, rep: dict[str, Any]) -> str:
    """A short paragraph for the project README: what the policy is and which targets it meets,
    written from the report so the README never restates numbers by hand."""
    prov = json.loads((policy_dir / "provenance.json").read_text())
    meta = json.loads((policy_dir / "policy.json").read_text())
    v = verdicts(rep)
    met = [f"{c} ({g})" for c, g, ok in v if ok]
    missed = [f"{c} ({g})" for c, g, ok in v if not ok]
    hours = prov.get("wall_time_s", 0) / 3600
    out = [
        f"The shipped policy, `{policy_dir.as_posix()}` ({meta['name']}: "
        f"{prov.get('env_steps', 0) / 1e6:.1f}M steps, {prov.get('num_envs')} envs, {hours:.1f} h"
        f" on {prov.get('hardware')}), evaluated in plain MuJoCo from its exported files, meets"
        f" {len(met)} of {len(v)} targets" + (" — all of them." if not missed else "."),
        "",
    ]
    if missed:
        out += ["Missed:", ""] + [f"- {m}" for m in missed] + [""]
    out += ["Met:", ""] + [f"- {m}" for m in met] + [""]
    out.append(f"Its [README]({policy_dir.as_posix()}/README.md) has every figure.")
    return "\n".join(out)


def write_summary_into(readme: Path, policy_dir: Path, rep: dict[str, Any]) -> None:
    text = readme.read_text()
    if SUMMARY_START not in text or SUMMARY_END not in text:
        raise SystemExit(f"{readme}: no {SUMMARY_START!r} ... {SUMMARY_END!r} block to replace")
    head, rest = text.split(SUMMARY_START, 1)
    _, tail = rest.split(SUMMARY_END, 1)
    body = summary_markdown(policy_dir, rep)
    readme.write_text(f"{head}{SUMMARY_START}\n{body}\n{SUMMARY_END}{tail}")
