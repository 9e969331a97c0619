"""`launch_scripts/preflight [--policy DIR] [--battery FILE] [--quick]`: is a policy ready for
the robot? Runs every scenario of a battery through policy_node and sim_bridge over DDS in
lockstep, each in its own private network namespace, and writes `out/preflight_<time>/`:
report.json, report.md (GO / NO-GO first), a heatmap per group, the worst run's tracking plot
and filmstrip, and the bags of the runs that failed.

Exit status: 0 GO, 1 NO-GO, 2 broken setup (missing binary or policy, a battery or scenario
that cannot be played: named).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen filmstrip; before anything imports mujoco

from reemc_tools.preflight import report as rp
from reemc_tools.preflight.battery import DEFAULT_BATTERY
from reemc_tools.preflight.runner import Job, Outcome, Runner, inner_argv, netns_available
from reemc_tools.stack import node_binary
from reemc_tools.topics import ROOT, default_policy

EXIT_GO, EXIT_NO_GO, EXIT_BROKEN = 0, 1, 2


class SetupError(RuntimeError):
    """The preflight cannot run: what is missing or broken, named."""


def run_dir_name(name: str) -> str:
    """A scenario name as a folder name (`mass_kg:hi@fwd1.0` -> `mass_kg-hi__fwd1.0`)."""
    s = name.replace(":", "-").replace("@", "__")
    return "".join(c if c.isalnum() or c in "._-+=" else "_" for c in s)


def meta_of(s: Any) -> rp.ScenarioMeta:
    _, _, col = rp.parse_name(s.name)
    return rp.ScenarioMeta(
        name=s.name,
        axis=s.axis,
        axis_value=s.axis_value,
        command_label=col,
        quick=bool(s.quick),
        seed=int(s.seed),
        duration_s=float(s.duration_s),
        variant=s.variant.to_dict(),
    )


def load_scenarios(battery: Path, quick: bool, only: Sequence[str] = ()) -> list[Any]:
    from sim_bridge.scenario import ScenarioError, load_battery

    if not battery.exists():
        raise SetupError(f"battery {battery} does not exist")
    try:
        scenarios = load_battery(battery)
    except ScenarioError as e:
        raise SetupError(str(e)) from None
    if quick:
        scenarios = [s for s in scenarios if s.quick]
    if only:
        missing = sorted(set(only) - {s.name for s in scenarios})
        if missing:
            raise SetupError(f"battery {battery} has no scenario {missing}")
        scenarios = [s for s in scenarios if s.name in set(only)]
    if not scenarios:
        raise SetupError(f"battery {battery}: no scenario selected" + (" (--quick)" * quick))
    return scenarios


def check_variants(scenarios: Sequence[Any]) -> None:
    """Each variant against the model (unknown body or joint ...), before anything starts."""
    import mujoco
    from sim_bridge.model import MODEL_PATH
    from sim_bridge.variant import VariantError

    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    for s in scenarios:
        try:
            s.variant.validate(model)
        except VariantError as e:
            raise SetupError(f"scenario {s.name!r}: {e}") from None


def check_setup(policy: Path) -> Path:
    if not (policy / "policy.json").exists():
        raise SetupError(f"policy {policy}: no policy.json")
    try:
        binary = node_binary()
    except FileNotFoundError as e:
        raise SetupError(str(e)) from None
    if not netns_available():
        raise SetupError(
            "`unshare -n` is not permitted here: the preflight runs DDS only inside private "
            "network namespaces (root or user namespaces needed)"
        )
    from reemc_tools.preflight.run_one import BRIDGE_MODULE_ENV

    module = os.environ.get(BRIDGE_MODULE_ENV) or "sim_bridge.cli"
    h = subprocess.run(
        [sys.executable, "-m", module, "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    if "--scenario" not in h.stdout:
        raise SetupError("sim_bridge has no --scenario mode (sim_bridge --help)")
    return binary


def load_run(run_dir: Path, scenario: Any, ranges: Any) -> tuple[rp.RunData, dict[str, Any]]:
    info = json.loads((run_dir / "run.json").read_text())
    z = np.load(run_dir / "track.npz")
    t = np.asarray(z["t"], dtype=np.float64)
    cmd = np.array([scenario.commands.command_at(float(x), ranges) for x in t]).reshape(-1, 3)
    run = rp.RunData(
        t=t,
        pos=z["pos"],
        quat=z["quat"],
        lin_vel_base=z["lin_vel_base"],
        ang_vel_base=z["ang_vel_base"],
        command=cmd,
        states=info.get("states", []),
    )
    return run, info


def bridge_summary(info: dict[str, Any]) -> dict[str, Any]:
    st = info.get("bridge_stats") or {}
    keep = (
        "ticks",
        "sim_time_s",
        "real_time_factor",
        "lockstep_timeouts",
        "commands_accepted",
        "commands_dropped",
        "commands_rejected",
        "commands_clamped",
        "commands_stale",
        "commands_future",
        "sensor_dropout_ticks",
        "command_drop_ticks",
        "cmd_vel_published",
    )
    out = {k: st[k] for k in keep if k in st}
    for k in ("variant", "scenario"):
        if k in st:
            out[k] = st[k]
    out["cut_short_after_fall"] = info.get("cut_short_after_fall", False)
    out["udp_receive_errors"] = info.get("udp_receive_errors", 0)
    return out


def evaluate_outcome(o: Outcome, scenario: Any, ranges: Any) -> rp.ScenarioResult:
    meta = meta_of(scenario)
    if o.timed_out:
        return rp.failed_result(meta, f"timed out after {o.job.timeout_s:.0f} s", o.wall_s)
    if o.cancelled:
        return rp.failed_result(meta, "cancelled", o.wall_s)
    try:
        run, info = load_run(o.job.out, scenario, ranges)
    except (OSError, ValueError, KeyError) as e:
        return rp.failed_result(meta, f"no run data ({e}); exit {o.rc}", o.wall_s)
    err = info.get("error") if o.rc != 0 else None
    if o.rc != 0 and err is None:
        err = f"run exited {o.rc}"
    res = rp.evaluate_run(meta, run, bridge_summary(info), wall_s=o.wall_s, error=err)
    res.run_dir = str(o.job.out)
    return res


def _progress(total: int, quiet: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="run", disable=quiet, dynamic_ncols=True, file=sys.stderr)


def run(a: argparse.Namespace) -> int:
    policy = Path(a.policy) if a.policy else default_policy()
    battery = Path(a.battery) if a.battery else DEFAULT_BATTERY
    try:
        scenarios = load_scenarios(battery, a.quick, a.only)
        check_variants(scenarios)
        check_setup(policy)
    except SetupError as e:
        print(f"preflight: broken setup: {e}", file=sys.stderr)
        return EXIT_BROKEN
    from sim_bridge.scenario import CommandRanges

    ranges = CommandRanges.from_contract(policy)
    out = Path(a.out) if a.out else ROOT / "out" / time.strftime("preflight_%Y%m%d_%H%M%S")
    a.out_dir = out
    runs_dir = out / "runs"
    if a.rebuild and not runs_dir.is_dir():
        print(f"preflight: broken setup: --rebuild: {runs_dir} does not exist", file=sys.stderr)
        return EXIT_BROKEN
    if not a.rebuild and runs_dir.exists():
        print(
            f"preflight: broken setup: {out} holds an earlier preflight (runs/); choose another "
            "--out, or --rebuild to write its report again",
            file=sys.stderr,
        )
        return EXIT_BROKEN
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"preflight: policy {policy}, battery {battery}{' (--quick)' if a.quick else ''}: "
        f"{len(scenarios)} scenarios, {a.jobs} at a time -> {out}",
        flush=True,
    )
    by_name = {s.name: s for s in scenarios}
    jobs = []
    for i, s in enumerate(scenarios):
        d = runs_dir / run_dir_name(s.name)
        args = [
            "--battery",
            str(battery.resolve()),
            "--scenario",
            s.name,
            "--policy",
            str(policy.resolve()),
            "--out",
            str(d),
        ]
        if a.bags != "none":
            args.append("--bag")
        jobs.append(Job(i, s.name, d, tuple(inner_argv(*args)), 1 + i % 100, a.run_timeout))
    if a.rebuild:  # the report again from a finished preflight's run folders
        rebuilt = {j.scenario: rebuild_result(j, by_name[j.scenario], ranges) for j in jobs}
        a.wall_s = sum(r.wall_s for r in rebuilt.values()) / max(1, a.jobs)
        a.started = None
        with contextlib.suppress(OSError, ValueError):  # the first report's timing
            first = json.loads((out / "report.json").read_text())
            a.wall_s, a.started = float(first["wall_s"]), first.get("started")
        return write_report(a, policy, battery, scenarios, ranges, out, rebuilt)
    runner = Runner(jobs=a.jobs, nice=a.nice)

    def on_term(signum: int, frame: FrameType | None) -> None:
        del frame
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, on_term)
    results: dict[str, rp.ScenarioResult] = {}
    broken: Outcome | None = None
    t0 = time.monotonic()
    a.started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    bar = _progress(len(jobs), a.quiet)
    falls = 0
    try:
        with contextlib.closing(runner.run_all(jobs, should_stop=lambda o: o.rc == 2)) as it:
            for o in it:
                if o.rc == 2 and broken is None:
                    broken = o
                    continue
                if o.cancelled:
                    continue
                r = evaluate_outcome(o, by_name[o.job.scenario], ranges)
                results[r.name] = r
                falls += r.fell
                bar.update(1)
                bar.set_postfix_str(f"falls {falls}, last {r.name}", refresh=True)
    except KeyboardInterrupt:
        bar.close()
        print("preflight: interrupted; every run stopped", file=sys.stderr)
        return 130
    finally:
        bar.close()
    wall = time.monotonic() - t0
    if broken is not None:
        why = _broken_reason(broken)
        print(
            f"preflight: broken setup: scenario {broken.job.scenario!r} could not be played: "
            f"{why}\n  (logs: {broken.job.out})",
            file=sys.stderr,
        )
        return EXIT_BROKEN
    a.wall_s = wall
    return write_report(a, policy, battery, scenarios, ranges, out, results)


def rebuild_result(job: Job, scenario: Any, ranges: Any) -> rp.ScenarioResult:
    """A result from the run folder a finished preflight left (`--rebuild`)."""
    wall = 0.0
    with contextlib.suppress(OSError, ValueError):
        wall = float(json.loads((job.out / "run.json").read_text()).get("wall_s", 0.0))
    r = evaluate_outcome(Outcome(job, 0, wall), scenario, ranges)
    if (job.out / "bag").exists():
        r.bag = str(job.out / "bag")
    return r


def write_report(
    a: argparse.Namespace,
    policy: Path,
    battery: Path,
    scenarios: Sequence[Any],
    ranges: Any,
    out: Path,
    results: dict[str, rp.ScenarioResult],
) -> int:
    by_name = {s.name: s for s in scenarios}
    wall = a.wall_s
    ordered = [results[s.name] for s in scenarios if s.name in results]
    info = {
        "policy": str(policy),
        "battery": str(battery),
        "quick": bool(a.quick),
        "jobs": a.jobs,
        "wall_s": wall,
        "started": a.started,
        "git_commit": _git_commit(),
        "cpu_count": os.cpu_count(),
    }
    images = write_figures(ordered, out, by_name, ranges, info)
    keep_bags(ordered, a.bags)
    (out / "report.json").write_text(json.dumps(rp.report_dict(ordered, info), indent=1))
    (out / "report.md").write_text(rp.report_markdown(ordered, info, images))
    v = rp.verdict(ordered)
    print(f"\npreflight: {v.word} ({len(ordered)} scenarios in {wall:.0f} s)")
    if not v.go:
        for label, names in (("fell", v.falls), ("errors", v.errors)):
            if names:
                print(f"  {label} ({len(names)}): {', '.join(names)}")
        print(
            f"  tracking within {rp.TRACKING_LIMIT}: {v.tracking_share:.0%} of runs "
            f"(needs {rp.TRACKING_SHARE:.0%})"
        )
    print(f"report: {out / 'report.md'}")
    return EXIT_GO if v.go else EXIT_NO_GO


def _broken_reason(o: Outcome) -> str:
    with contextlib.suppress(OSError, ValueError):
        info = json.loads((o.job.out / "run.json").read_text())
        if info.get("error"):
            log = (o.job.out / "sim_bridge.log").read_text(errors="replace").strip()
            last = log.splitlines()[-1] if log else ""
            return f"{info['error']}; its log ends: {last}" if last else str(info["error"])
    return o.log_tail.strip().splitlines()[-1] if o.log_tail.strip() else f"exit {o.rc}"


def _git_commit() -> str | None:
    r = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return r.stdout.strip() or None


def write_figures(
    results: Sequence[rp.ScenarioResult],
    out: Path,
    by_name: dict[str, Any],
    ranges: Any,
    info: dict[str, Any] | None = None,
) -> list[tuple[str, str]]:
    from reemc_tools.preflight import plots

    images = plots.save_all(rp.heatmaps(results), out)
    if results:
        v = rp.verdict(results)
        policy = Path(str((info or {}).get("policy", ""))).name
        title = f"preflight {policy}: {v.word}, {len(v.falls)} of {v.runs} scenarios fell"
        plots.overview_png(results, out / "heatmap_overview.png", title)
        images.insert(0, ("heatmap: every scenario", "heatmap_overview.png"))
    worst = rp.worst_run(results)
    if worst is not None and worst.run_dir is not None:
        run, _ = load_run(Path(worst.run_dir), by_name[worst.name], ranges)
        plots.tracking_png(worst, run, out / "worst_tracking.png")
        k = 1 if results else 0  # after the overview
        images.insert(k, (f"worst run: {worst.name} (tracking)", "worst_tracking.png"))
        z = dict(np.load(Path(worst.run_dir) / "track.npz"))
        t_end = None if worst.fall_time_s is None else worst.fall_time_s + 0.5
        if plots.filmstrip_png(z, out / "worst_filmstrip.png", t_end=t_end):
            images.insert(k + 1, (f"worst run: {worst.name} (filmstrip)", "worst_filmstrip.png"))
    return images


def keep_bags(results: Sequence[rp.ScenarioResult], mode: str) -> None:
    """Bags of failed runs stay (`bag` in report.json); the others go unless --bags all."""
    for r in results:
        if r.run_dir is None:
            continue
        bag = Path(r.run_dir) / "bag"
        if not bag.exists():
            continue
        if mode == "all" or not r.passed:
            r.bag = str(bag)
        else:
            shutil.rmtree(bag, ignore_errors=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="preflight", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", help=f"policy folder (default {default_policy().relative_to(ROOT)})")
    p.add_argument("--battery", help=f"battery YAML (default {DEFAULT_BATTERY.relative_to(ROOT)})")
    p.add_argument("--quick", action="store_true", help="the battery's `quick: true` subset")
    p.add_argument("--out", help="output folder (default out/preflight_<time>)")
    p.add_argument(
        "--jobs",
        type=int,
        default=max(1, os.cpu_count() or 1),
        help="scenarios at a time (default: one per core; each run is a Python bridge, the "
        "node and a Python listener, about one core)",
    )
    p.add_argument(
        "--nice",
        type=int,
        default=int(os.environ.get("REEMC_NICE", "0") or 0),
        help="niceness of the runs (default $REEMC_NICE or 0)",
    )
    p.add_argument(
        "--bags",
        choices=("failed", "all", "none"),
        default="failed",
        help="which runs keep a rosbag2 bag (default: the failed ones)",
    )
    p.add_argument("--only", nargs="+", default=(), metavar="NAME", help="only these scenarios")
    p.add_argument(
        "--run-timeout",
        type=float,
        default=180.0,
        metavar="S",
        help="a scenario's process tree is ended after S seconds of wall time (default 180)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--rebuild",
        action="store_true",
        help="run nothing: write the report again from --out's run folders",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return run(a)
    except KeyboardInterrupt:
        # after the runs (they handle their own interrupt): the figures or the report were
        # being written, and the run folders are complete
        out = getattr(a, "out_dir", None)
        again = f": `--rebuild --out {out}` writes it from the finished runs" if out else ""
        print(f"preflight: interrupted while writing the report{again}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
