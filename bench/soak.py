"""Soak (issue 15): policy_node + sim_bridge over DDS in real time for N minutes, inside
`unshare -n`, with a random joystick, pushes and sensor dropouts.

    bench/soak --minutes 60                      # the hour; writes bench/results/soak/
    bench/soak --minutes 2 --out /tmp/soak       # what CI runs (tests/test_soak.py)

The plan (pure, seeded): a new /cmd_vel every 0.5-3 s across the contract's ranges (zero one
time in five), published at 20 Hz like a joystick; a 0.2 s push of 40-120 N in a random
horizontal direction every 15-40 s; 2-3 ticks without sensors every 10-30 s (below the node's
0.1 s sensor timeout). It reports falls (base below 0.55 m; the harness then resets the sim and
the node and goes on), RSS of both processes every 5 s and its growth after the first minute
(target <= 5 %), CPU per tick of both, the node's overruns (against those of a bare sleep loop
beside it, `rt_floor`: the machine's own stalls) and the bridge's late ticks, every
safety transition, /cmd_vel messages sent vs counted by the node (lost or repeated), and
/joint_commands stamps (gaps, repeats). The plot shows them over time.

A reset puts the bridge's sim time back to 0, so pushes and dropouts (scheduled in sim time)
start over after a fall; with no falls (the target) the schedule is as planned.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from reemc_tools import proctree, stack
from reemc_tools.topics import TRAINED_POLICY

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, cpu_ns, machine, rss_kib, write_json  # noqa: E402

NODE_BIN = REPO / "target" / "release" / "policy_node"
FLOOR_BIN = REPO / "target" / "release" / "rt_floor"  # cargo build --release -p reemc_bench
POLICY = TRAINED_POLICY
FALL_Z = 0.55  # base height (m): below it the robot is down
SAMPLE_EVERY_S = 5.0
JOY_HZ = 20.0


# ------------------------------------------------------------------------------------------
# the plan (pure)


@dataclass(frozen=True)
class Plan:
    duration_s: float
    commands: list[tuple[float, tuple[float, float, float]]]  # (from t, (vx, vy, wz))
    pushes: list[tuple[float, float, float, float]]  # (t, duration, fx, fy)
    dropouts: list[tuple[float, float]]  # (t, duration) sim seconds


def make_plan(
    seed: int,
    duration_s: float,
    lower: list[float],
    upper: list[float],
    period_s: float,
    start_s: float = 3.0,
) -> Plan:
    """Seeded joystick, pushes and dropouts for `duration_s` (the first `start_s`: stand up)."""
    rng = random.Random(seed)
    commands: list[tuple[float, tuple[float, float, float]]] = [(0.0, (0.0, 0.0, 0.0))]
    t = start_s
    while t < duration_s:
        if rng.random() < 0.2:
            cmd = (0.0, 0.0, 0.0)
        else:
            cmd = tuple(round(rng.uniform(lo, hi), 3) for lo, hi in zip(lower, upper, strict=True))
        commands.append((t, cmd))  # type: ignore[arg-type]
        t += rng.uniform(0.5, 3.0)
    pushes = []
    t = start_s + 12.0
    while t < duration_s - 1.0:
        f, a = rng.uniform(40.0, 120.0), rng.uniform(0.0, 2.0 * math.pi)
        pushes.append((round(t, 3), 0.2, round(f * math.cos(a), 1), round(f * math.sin(a), 1)))
        t += rng.uniform(15.0, 40.0)
    dropouts = []
    t = start_s + 7.0
    while t < duration_s - 1.0:
        k = round(t / period_s)
        n = rng.choice((2, 3))
        # [k - 1/2, k + n - 1/2) periods: exactly n ticks go unpublished
        dropouts.append((round((k - 0.5) * period_s, 6), n * period_s))
        t += rng.uniform(10.0, 30.0)
    return Plan(duration_s, commands, pushes, dropouts)


def command_at(plan: Plan, t: float) -> tuple[float, float, float]:
    cur = plan.commands[0][1]
    for t0, c in plan.commands:
        if t0 > t:
            break
        cur = c
    return cur


def rss_growth(samples: list[dict[str, Any]], key: str, after_s: float = 60.0) -> float | None:
    """Growth of RSS after the first `after_s`: max later / first sample at or after it - 1."""
    later = [s[key] for s in samples if s["t"] >= after_s and s.get(key)]
    if len(later) < 2:
        return None
    return max(later) / later[0] - 1.0


def stamp_gaps(stamps_ns: list[int], period_ns: int) -> dict[str, int]:
    """Lost ticks (gaps between consecutive stamps, in periods, minus one) and repeats."""
    lost = repeated = 0
    for a, b in zip(stamps_ns, stamps_ns[1:], strict=False):
        if b == a:
            repeated += 1
        elif b > a:
            lost += max(0, round((b - a) / period_ns) - 1)
    return {"lost_ticks": lost, "repeated": repeated}


# ------------------------------------------------------------------------------------------
# inside the namespace


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)  # ground truth, wall seconds from start
    z: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)
    vy: list[float] = field(default_factory=list)
    wz: list[float] = field(default_factory=list)
    cmd_t: list[float] = field(default_factory=list)
    cmd: list[tuple[float, float, float]] = field(default_factory=list)


def inner(a: argparse.Namespace) -> None:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    contract = json.loads((Path(a.policy) / "policy.json").read_text())
    period = float(contract["control_period_s"])
    duration = a.minutes * 60.0
    c = contract["commands"]
    plan = make_plan(a.seed, duration, c["lower"], c["upper"], period)
    write_json(out / "plan.json", asdict(plan))

    dds.configure_cyclone()
    dp = dds.make_participant(dds.domain_id_from_env())

    def rd(name: str, typ: type, reliable: bool) -> dds.Reader:
        q = dds.reliable_qos(10_000) if reliable else dds.sensor_qos(depth=10_000)
        return dds.Reader(dp, Topic(dp, dds.dds_topic_name(name), typ), q)

    def wr(name: str, typ: type, depth: int = 1) -> Any:
        return DataWriter(dp, Topic(dp, dds.dds_topic_name(name), typ), qos=dds.reliable_qos(depth))

    gt_r = rd("/sim/ground_truth", msgs.Odometry, False)
    state_r = rd("/policy/state", msgs.String, True)
    jc_r = rd("/joint_commands", msgs.JointState, True)
    cmd_w = wr("/cmd_vel", msgs.Twist)
    reset_w = wr("/sim/reset", msgs.String, 4)
    op_w = wr("/policy/operator", msgs.String, 4)

    bridge_argv = stack.bridge_argv("--policy", str(a.policy))
    bridge_argv += ["--seed", str(a.seed), "--duration", str(duration + 10.0)]
    bridge_argv += ["--stats-json", str(out / "bridge_stats.json"), "--no-rosout"]
    for t, d, fx, fy in plan.pushes:
        bridge_argv += ["--push", f"{t}:{d}:{fx},{fy},0"]
    for t, d in plan.dropouts:
        bridge_argv += ["--sensor-dropout", f"{t}:{d}"]
    if a.knockdown_s is not None:  # sim time, so again after every reset: recovery, over and over
        bridge_argv += ["--push", f"{a.knockdown_s}:0.3:900,0,0"]
    node_argv = stack.node_argv(a.policy, "realtime", a.node_param, binary=NODE_BIN)
    # bridge, node and witness: stopped in reverse (witness 2 s; node 5 s and bridge 15 s after
    # SIGINT), each then with its whole tree
    procs = stack.Stack(stack.child_env(rust_log="force"), cwd=REPO)
    sigint = signal.SIGINT
    bridge = procs.bridge(
        bridge_argv, out / "sim_bridge.log", stop_signal=sigint, stop_timeout_s=15.0
    )
    node = procs.node(node_argv, out / "policy_node.log", stop_signal=sigint, stop_timeout_s=5.0)
    # A witness of the machine itself: a bare absolute-deadline sleep loop at the node's period
    # and nice, beside it for the whole soak. Its overruns are stalls no program could avoid,
    # so the node's own overruns can be told from the host's.
    witness = None
    if FLOOR_BIN.exists():
        witness_argv = [str(FLOOR_BIN), "--period-s", str(period), "--duration-s", str(duration)]
        witness_argv += ["--out", str(out / "rt_floor.json")]
        (out / "rt_floor.json").unlink(missing_ok=True)
        witness = procs.start("rt_floor", witness_argv, env=os.environ, stop_timeout_s=2.0)
    witness_t0 = time.monotonic()

    # /cmd_vel is reliable and volatile: what is written before the node matches is not for it
    end = time.monotonic() + 60.0
    while cmd_w.get_publication_matched_status().current_count == 0 and time.monotonic() < end:
        if node.poll() is not None:
            raise SystemExit(f"policy_node exited {node.returncode}; see {out}/policy_node.log")
        time.sleep(0.02)
    trace = Trace()
    samples: list[dict[str, Any]] = []
    transitions: list[dict[str, Any]] = []
    seen_tr: set[tuple] = set()
    falls: list[float] = []
    recoveries: list[dict[str, Any]] = []
    jc_stamps: list[int] = []
    last_state: dict[str, Any] = {}
    sent = 0
    t_start = time.monotonic()
    next_joy = next_sample = t_start
    cpu0: dict[str, tuple[float, int, int]] = {}
    gt_count = 0
    down_since: float | None = None
    damping_since: float | None = None
    cooldown_until = 0.0
    node_reset_due: float | None = None
    gt_stamp_s = 1e9  # sim time of the newest ground truth
    try:
        while True:
            now = time.monotonic()
            t = now - t_start
            if t >= duration:
                break
            if bridge.poll() is not None or node.poll() is not None:
                raise SystemExit(
                    f"a process exited early: bridge {bridge.poll()} node {node.poll()}"
                )
            if now >= next_joy:
                cmd = command_at(plan, t)
                cmd_w.write(
                    msgs.Twist(
                        linear=msgs.Vector3(x=cmd[0], y=cmd[1]), angular=msgs.Vector3(z=cmd[2])
                    )
                )
                sent += 1
                trace.cmd_t.append(t)
                trace.cmd.append(cmd)
                next_joy += 1.0 / JOY_HZ
            for m in gt_r.take(0.01, max_samples=1024):
                gt_count += 1
                gt_stamp_s = msgs.ns_from_time(m.header.stamp) * 1e-9
                if gt_count % 5:  # 10 Hz in the trace is plenty for an hour
                    continue
                trace.t.append(time.monotonic() - t_start)
                trace.z.append(m.pose.pose.position.z)
                tw = m.twist.twist
                trace.vx.append(tw.linear.x)
                trace.vy.append(tw.linear.y)
                trace.wz.append(tw.angular.z)
            for s in state_r.take(0.0, max_samples=1024):
                try:
                    last_state = json.loads(s.data)
                except json.JSONDecodeError:
                    continue
                tr = last_state.get("last_transition")
                if tr and (key := (tr["from"], tr["to"], tr["at"])) not in seen_tr:
                    seen_tr.add(key)
                    transitions.append({**tr, "wall_s": round(t, 3)})
            for m in jc_r.take(0.0, max_samples=1024):
                jc_stamps.append(msgs.ns_from_time(m.header.stamp))
            # falls and recovery: put the robot back up (/sim/reset), then reset the node
            # (DAMPING latches until `reset`). Its stand ramp starts from the newest pose it
            # has, so once the first post-reset sample is out, and no later: meanwhile its
            # DAMPING targets follow the robot down (waiting 0.1-0.3 s of sim time let it sag
            # far enough that the stand ramp then fell, 7 times in a row in the first hour).
            z = trace.z[-1] if trace.z else 1.0
            if node_reset_due is not None and (gt_stamp_s < 0.3 or t >= node_reset_due):
                op_w.write(msgs.String(data="reset"))
                node_reset_due, cooldown_until = None, t + 5.0
            elif node_reset_due is None and t >= cooldown_until:
                why = None
                down_since = (down_since or t) if z < FALL_Z else None
                if down_since is not None and t - down_since > 0.5:
                    why = "fall"
                    falls.append(round(t, 2))
                damping_since = (
                    (damping_since or t) if last_state.get("mode") == "DAMPING" else None
                )
                if why is None and damping_since is not None and t - damping_since > 1.0:
                    why = "damping"
                if why is not None:
                    # hold the reset pose 0.1 s: until the node's reset lands, its DAMPING
                    # targets would let the robot sag (a stand ramp from a sag can fall)
                    reset_w.write(msgs.String(data=json.dumps({"seed": a.seed, "hold_s": 0.1})))
                    recoveries.append({"wall_s": round(t, 2), "why": why})
                    node_reset_due, down_since, damping_since = t + 2.0, None, None
                    gt_stamp_s = 1e9
            if now >= next_sample:
                row: dict[str, Any] = {"t": round(t, 2)}
                row["node_overruns"] = last_state.get("loop", {}).get("overruns")
                ticks = {"node": int(last_state.get("counters", {}).get("ticks", 0))}
                ticks["bridge"] = gt_count
                for who, p in (("bridge", bridge), ("node", node)):
                    r, c_ns = rss_kib(p.pid), cpu_ns(p.pid)
                    row[f"{who}_rss_kib"] = r[0] if r else None
                    if c_ns is not None:
                        if who in cpu0 and ticks[who] > cpu0[who][2]:
                            dn = ticks[who] - cpu0[who][2]
                            row[f"{who}_cpu_us_per_tick"] = round(
                                (c_ns - cpu0[who][1]) / dn / 1e3, 2
                            )
                        cpu0[who] = (t, c_ns, ticks[who])
                samples.append(row)
                next_sample += SAMPLE_EVERY_S
        # the node's counters come at 10 Hz: let the last ones arrive
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            for s in state_r.take(0.05, max_samples=1024):
                with contextlib.suppress(json.JSONDecodeError):
                    last_state = json.loads(s.data)
            for m in jc_r.take(0.0, max_samples=1024):
                jc_stamps.append(msgs.ns_from_time(m.header.stamp))
        if witness is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                witness.wait(timeout=30.0)  # it ran for `duration` from about when the node did
    finally:
        procs.stop()  # the witness, the node, the bridge
        dds.delete_entities(dds.shutdown_order(dp, [gt_r, state_r, jc_r], [cmd_w, reset_w, op_w]))
    bstats = (
        json.loads((out / "bridge_stats.json").read_text())
        if (out / "bridge_stats.json").exists()
        else {}
    )
    counters = last_state.get("counters", {})
    loop = last_state.get("loop", {})
    received = int(counters.get("cmd_msgs", 0))
    report: dict[str, Any] = {
        "minutes": a.minutes,
        "seed": a.seed,
        "policy": str(a.policy),
        "falls": len(falls),
        "fall_times_s": falls,
        "recoveries": recoveries,
        "rss_growth_after_1min": {
            "bridge": rss_growth(samples, "bridge_rss_kib"),
            "node": rss_growth(samples, "node_rss_kib"),
        },
        "rss_kib_first_last": {
            w: [samples[0].get(f"{w}_rss_kib"), samples[-1].get(f"{w}_rss_kib")]
            if samples
            else None
            for w in ("bridge", "node")
        },
        "cpu_us_per_tick_median": {
            w: _median([s[f"{w}_cpu_us_per_tick"] for s in samples if f"{w}_cpu_us_per_tick" in s])
            for w in ("bridge", "node")
        },
        "node_loop": loop,
        "node_counters": counters,
        "machine_stalls": stall_witness(out / "rt_floor.json", witness_t0 - t_start, samples),
        "bridge": {
            k: bstats.get(k)
            for k in (
                "ticks",
                "real_time_factor",
                "late_ticks",
                "slips",
                "lateness_p99_ms",
                "sensor_dropout_ticks",
                "commands_accepted",
                "commands_rejected",
                "resets",
            )
        },
        "safety_transitions": transitions,
        "damping_entries": sum(1 for x in transitions if x["to"] == "DAMPING"),
        "first_damping": next((x for x in transitions if x["to"] == "DAMPING"), None),
        "node_params": a.node_param,
        "cmd_vel": {
            "sent": sent,
            "counted_by_node": received,
            "lost": max(0, sent - received),
            "repeated": max(0, received - sent),
        },
        "joint_commands": {
            "received": len(jc_stamps),
            **stamp_gaps(jc_stamps, round(period * 1e9)),
        },
        "planned": {
            "pushes": len(plan.pushes),
            "dropouts": len(plan.dropouts),
            "commands": len(plan.commands),
        },
        "machine": machine(),
        "samples": samples,
    }
    write_json(out / "soak.json", report)
    plot(out / "soak.png", trace, samples, transitions, falls, plan)
    print(
        json.dumps(
            {
                k: report[k]
                for k in (
                    "falls",
                    "rss_growth_after_1min",
                    "cmd_vel",
                    "joint_commands",
                    "damping_entries",
                )
            }
        )
    )


def stall_witness(
    path: Path, offset_s: float, samples: list[dict[str, Any]]
) -> dict[str, Any] | str:
    """What the bare sleep loop beside the soak saw (overruns, > 1 period late, and lateness),
    its overruns on the soak's clock (`offset_s`: the witness's start on it), and the node's
    overruns split by whether the witness stalled in the same 5 s sample window."""
    if not path.exists():
        return f"no witness: {FLOOR_BIN} not built or did not finish"
    f = json.loads(path.read_text())["sleep"]
    late = f["lateness_us"]
    at = [round(x + offset_s, 2) for x in f.get("overrun_at_s", [])]
    return {
        "what": "rt_floor's absolute-deadline thread::sleep loop at the node's period, beside",
        "overruns": f["overruns"],
        "overrun_at_s": at,
        "ticks": f["ticks"],
        "lateness_us_p99": late["p99"],
        "lateness_us_max": late["max"],
        "node_overruns": node_overruns_by_stall(samples, at),
    }


def node_overruns_by_stall(samples: list[dict[str, Any]], stalls_s: list[float]) -> dict[str, int]:
    """The node's overruns (cumulative in the samples) in windows where the witness also
    overran (1 s of slack each side) and in the others."""
    out = {"with_a_machine_stall": 0, "without": 0}
    prev_t, prev = 0.0, 0
    for row in samples:
        n = row.get("node_overruns")
        if n is None:
            continue
        if n > prev:
            hit = any(prev_t - 1.0 <= x <= row["t"] + 1.0 for x in stalls_s)
            out["with_a_machine_stall" if hit else "without"] += n - prev
        prev_t, prev = row["t"], n
    return out


def _median(v: list[float]) -> float | None:
    v = sorted(v)
    return v[len(v) // 2] if v else None


def plot(
    path: Path,
    tr: Trace,
    samples: list[dict[str, Any]],
    transitions: list[dict[str, Any]],
    falls: list[float],
    plan: Plan,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    ax[0].plot(tr.t, tr.z, lw=0.7, label="base height")
    ax[0].axhline(FALL_Z, color="r", lw=0.5, ls="--", label="fall threshold")
    for f in falls:
        ax[0].axvline(f, color="r", lw=1.0)
    for x in transitions:
        ax[0].axvline(x["wall_s"], color="orange" if x["to"] == "DAMPING" else "g", lw=0.4)
    ax[0].set_ylabel("z (m)")
    ax[0].legend(loc="lower right", fontsize=7)
    ax[0].set_title("soak: falls (red), safety transitions (green; DAMPING orange)")
    if tr.cmd:
        for i, (lbl, meas) in enumerate((("vx", tr.vx), ("vy", tr.vy), ("wz", tr.wz))):
            ax[1].plot(tr.cmd_t, [c[i] for c in tr.cmd], lw=0.8, label=f"{lbl} cmd", color=f"C{i}")
            ax[1].plot(tr.t, meas, lw=0.4, alpha=0.6, color=f"C{i}")
    for t, *_ in plan.pushes:
        ax[1].axvline(t, color="k", lw=0.3)
    ax[1].set_ylabel("command / measured")
    ax[1].legend(loc="upper right", fontsize=7, ncol=3)
    ts = [s["t"] for s in samples]
    for w in ("bridge", "node"):
        ax[2].plot(ts, [(s.get(f"{w}_rss_kib") or 0) / 1024 for s in samples], label=w)
        ax[3].plot(ts, [s.get(f"{w}_cpu_us_per_tick", float("nan")) for s in samples], label=w)
    ax[2].set_ylabel("RSS (MiB)")
    ax[2].legend(fontsize=7)
    ax[3].set_ylabel("CPU µs / tick")
    ax[3].set_xlabel("wall time (s)")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------------------


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--out", default=str(REPO / "bench" / "results" / "soak"))
    p.add_argument("--policy", default=str(POLICY))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--domain", type=int, default=91)
    p.add_argument(
        "--node-param",
        action="append",
        default=[],
        metavar="K=V",
        help="extra policy_node parameter, e.g. sensor_timeout_s=0.3 (default: the node's)",
    )
    p.add_argument(
        "--knockdown-s",
        type=float,
        metavar="S",
        help="a 900 N push at sim time S that fells the robot: since a reset starts sim time "
        "again, it recurs S after every recovery (to check the recovery itself)",
    )
    p.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.inner:
        inner(a)
        return
    if not NODE_BIN.exists():
        raise SystemExit(f"{NODE_BIN} missing: cargo build --release -p policy_node")
    args = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:], "--inner"]
    script = (
        f"set -e; ip link set lo up; export ROS_DOMAIN_ID={a.domain}; unset CYCLONEDDS_URI; "
        "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; exec "
        + " ".join(shlex.quote(x) for x in args)
    )
    budget = a.minutes * 60.0 + 180.0
    try:  # every DDS participant in a private network namespace; a timeout ends the tree
        r = proctree.run(["unshare", "-n", "bash", "-c", script], timeout=budget, cwd=REPO)
    except subprocess.TimeoutExpired as e:
        raise SystemExit(f"soak: no result within {budget:.0f} s") from e
    if r.returncode != 0:
        raise SystemExit(f"soak failed (exit {r.returncode}); logs in {a.out}")
    print(f"soak: report {a.out}/soak.json, plot {a.out}/soak.png")


if __name__ == "__main__":
    main()
