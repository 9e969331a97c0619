"""DDS benchmarks of the node in the loop, each against its floor in the same run.

    python bench/dds_bench.py e2e      --ticks 2000 --blocks 2 --out bench/results/e2e.json
    python bench/dds_bench.py jitter   --duration 300 --out bench/results/jitter.json
    python bench/dds_bench.py lockstep --sim-seconds 40 --out bench/results/lockstep.json

Every DDS participant runs inside a private network namespace (`unshare -n`, loopback up) with
its own ROS_DOMAIN_ID: this script re-runs itself there (`--inner`), and starts the node, the
RustDDS echo and the bridge as its children. Every child and the namespace have timeouts.

* e2e: the bridge's own DDS stack (sim_bridge.BridgeIO: Cyclone, the six sensor messages of one
  tick built from a real `Sim` snapshot) publishes tick k and times until `/joint_commands`
  stamped t_k arrives. Responders, in alternating blocks: `policy_node --mode lockstep` and the
  floor `dds_echo` (RustDDS, same QoS and loop, answers without computing anything). The
  snapshot is held constant (robot standing upright) so the node stays WALKING and runs its
  MLP on every tick.
* jitter: `policy_node --mode realtime` at the contract period fed at 50 Hz, the feed
  phase-locked to the node's deadlines (`--feed-phase-ms`, default mid-period); the period
  error is taken from the stamps the node writes on `/joint_commands` right after each drain;
  overruns and the real-time settings in force from the node's `/policy/state`; `rt_floor`
  (OS timer floor: nanosleep and mio poll loops) runs over exactly the node's measured window,
  with the same real-time settings (`--fifo`, `--cpus`, `--lock-memory`), its loops laid out
  milliseconds from the node's tick (`--floor-phase`); the ratio node / floor is in
  `node_over_floor`, and that of two identical floor loops in `floor_twin_over_floor`.
* lockstep: `sim_bridge --lockstep` with the node (fall checks off so it runs the policy the
  whole time) vs with `dds_echo`; simulated seconds per wall second and both processes' RSS.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from reemc_tools import proctree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, LoadProbe, _cmdline, cpu_ns, rss_kib, stats_us, write_json  # noqa: E402

TARGET = REPO / "target" / "release"
NODE_BIN = TARGET / "policy_node"
ECHO_BIN = TARGET / "dds_echo"
FLOOR_BIN = TARGET / "rt_floor"
POLICY = REPO / "weights" / "random_init"
# run the policy whatever the robot does (a random policy falls; the node would go DAMPING)
NODE_PARAMS = ["-p", "max_tilt_rad=3.2", "-p", "stand_ramp_s=0.5", "-p", "stand_settle_s=0.2"]


def log(msg: str) -> None:
    print(f"[dds_bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


OUR_PROGRAMS = ("policy_node", "dds_echo", "rt_floor")
OUR_SCRIPTS = ("sim_bridge.cli", "-m sim_bridge", "dds_bench.py", "bench/soak")


def _ancestors() -> set[int]:
    out, pid = set(), os.getpid()
    while pid > 1:
        out.add(pid)
        try:
            s = Path(f"/proc/{pid}/stat").read_text()
            pid = int(s[s.rindex(")") + 2 :].split()[1])
        except (OSError, ValueError, IndexError):
            break
    return out


def other_dds_processes() -> list[str]:
    """Node, echo, floor, bridge or benchmark processes running outside this run (a previous
    step's, or another user's): each wakes at its own period and shares the cores."""
    mine = _ancestors()
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) in mine:
            continue
        try:
            comm = (d / "comm").read_text().strip()
            st = (d / "stat").read_text()
            if st[st.rindex(")") + 2] == "Z":
                continue
        except (OSError, ValueError, IndexError):
            continue
        cmd = _cmdline(int(d.name))
        if comm in OUR_PROGRAMS or (
            comm.startswith("python") and any(x in cmd for x in OUR_SCRIPTS)
        ):
            found.append(f"{d.name} {cmd[:120]}")
    return sorted(found)


def wait_quiet(timeout_s: float) -> dict[str, Any]:
    """Wait until no other node/bridge/benchmark process runs (up to `timeout_s`); what was
    seen, and what was still there, goes into the result."""
    t0 = time.monotonic()
    first = other_dds_processes()
    left = first
    while left and time.monotonic() - t0 < timeout_s:
        time.sleep(0.2)
        left = other_dds_processes()
    if left:
        log(f"timing with other DDS processes still running after {timeout_s:.0f} s: {left}")
    return {
        "seen_at_start": first,
        "waited_s": round(time.monotonic() - t0, 2),
        "still_running": left,
    }


# ------------------------------------------------------------------------------------------
# namespace plumbing


def run_in_netns(args: list[str], domain: int, timeout_s: float) -> None:
    """Re-run this script with `args --inner` in a private network namespace."""
    cmd = " ".join(shlex.quote(x) for x in [sys.executable, str(Path(__file__)), *args, "--inner"])
    script = (
        f"set -e; ip link set lo up; export ROS_DOMAIN_ID={domain}; unset CYCLONEDDS_URI; "
        f"export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; exec {cmd}"
    )
    try:  # a timeout ends the whole tree, not only `unshare` (issue 15.2)
        r = proctree.run(["unshare", "-n", "bash", "-c", script], timeout=timeout_s, cwd=REPO)
    except subprocess.TimeoutExpired as e:
        raise SystemExit(f"dds_bench {args[0]}: no result within {timeout_s:.0f} s") from e
    if r.returncode != 0:
        raise SystemExit(f"dds_bench {args[0]}: failed (exit {r.returncode})")


class Child:
    """A child process with a log file, stopped (TERM, then KILL) on exit."""

    def __init__(self, name: str, argv: list[str], logdir: Path) -> None:
        for p in argv[:1]:
            if "/" in p and not Path(p).exists():
                raise SystemExit(f"{p} missing: build it (cargo build --release ...)")
        self.name = name
        self.log_path = logdir / f"{name}.log"
        self.log = self.log_path.open("w")
        env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "error"))
        self.p = proctree.popen(argv, stdout=self.log, stderr=subprocess.STDOUT, cwd=REPO, env=env)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self) -> int | None:
        proctree.stop(self.p, timeout_s=5.0)
        self.log.close()
        return self.p.returncode

    def tail(self) -> str:
        try:
            return "".join(self.log_path.read_text(errors="replace").splitlines(True)[-15:])
        except OSError:
            return ""


def wait_matched(io: Any, child: Child, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not child.alive():
            raise SystemExit(f"{child.name} exited early:\n{child.tail()}")
        if io.matched_command_writers() > 0 and io.matched_sensor_readers() > 0:
            return
        time.sleep(0.01)
    raise SystemExit(f"{child.name} not discovered within {timeout_s} s:\n{child.tail()}")


def node_argv(mode: str) -> list[str]:
    return [str(NODE_BIN), "--policy-dir", str(POLICY), "--mode", mode, *NODE_PARAMS]


# ------------------------------------------------------------------------------------------
# e2e


def inner_e2e(a: argparse.Namespace) -> None:
    from sim_bridge import msgs
    from sim_bridge.bridge import BridgeIO, Topics, snapshot_to_messages
    from sim_bridge.sim import Sim

    logdir = Path(a.logdir)
    io = BridgeIO(int(os.environ["ROS_DOMAIN_ID"]), Topics(), rosout=False)
    sim = Sim()
    snap0 = sim.read_sensors()
    period_ns = round(sim.control_period_s * 1e9)
    tick = 0
    samples: dict[str, list[int]] = {"policy_node": [], "dds_echo": []}
    lost: dict[str, int] = {"policy_node": 0, "dds_echo": 0}
    rss: dict[str, int] = {}
    cpu: dict[str, list[int]] = {"policy_node": [0, 0], "dds_echo": [0, 0]}  # ns, ticks
    probe = LoadProbe()
    own: list[int] = []
    order = ["dds_echo", "policy_node"] * a.blocks
    for who in order:
        argv = (
            node_argv("lockstep")
            if who == "policy_node"
            else [str(ECHO_BIN), "--duration-s", str(a.ticks * 0.05 + 60)]
        )
        child = Child(f"e2e_{who}_{len(own)}", argv, logdir)
        own.append(child.p.pid)
        try:
            wait_matched(io, child)
            c0 = 0
            for i in range(a.warmup + a.ticks):
                if i == a.warmup:
                    c0 = cpu_ns(child.p.pid) or 0
                tick += 1
                snap = dataclasses.replace(snap0, tick=tick, time_ns=tick * period_ns)
                m = snapshot_to_messages(snap)
                t0 = time.perf_counter_ns()
                io.publish(m)
                got = False
                deadline = t0 + int(a.timeout * 1e9)
                while not got and time.perf_counter_ns() < deadline:
                    rest = (deadline - time.perf_counter_ns()) / 1e9
                    for cmd in io.take_commands(max(rest, 1e-6)):
                        if msgs.ns_from_time(cmd.header.stamp) == snap.time_ns:
                            got = True
                t1 = time.perf_counter_ns()
                if i >= a.warmup:
                    if got:
                        samples[who].append(t1 - t0)
                    else:
                        lost[who] += 1
            c1 = cpu_ns(child.p.pid)
            if c1 is not None:
                cpu[who][0] += c1 - c0
                cpu[who][1] += a.ticks
            r = rss_kib(child.p.pid)
            if r is not None:
                rss[who] = max(rss.get(who, 0), r[0])
        finally:
            rc = child.stop()
            if rc not in (0, -15, None):
                log(f"{who} exited {rc}:\n{child.tail()}")
    load = probe.finish(own)
    res: dict[str, Any] = {
        "ticks_per_block": a.ticks,
        "blocks": a.blocks,
        "publisher": "sim_bridge BridgeIO (Cyclone DDS, Python): JointState, Imu, 2 WrenchStamped, "
        "Odometry, Clock per tick",
        "rtt_us": {k: stats_us(v) for k, v in samples.items()},
        "lost": lost,
        "rss_kib": rss,
        "responder_cpu_us_per_tick": {
            k: v[0] / v[1] / 1e3 if v[1] else None for k, v in cpu.items()
        },
        "load": load,
    }
    node, floor = res["rtt_us"]["policy_node"], res["rtt_us"]["dds_echo"]
    res["node_adds_us"] = {k: node[k] - floor[k] for k in ("p50", "p90", "p99")}
    write_json(Path(a.out), res)
    np.savez_compressed(
        Path(a.out).with_suffix(".npz"), **{k: np.asarray(v) for k, v in samples.items()}
    )
    io.close()


# ------------------------------------------------------------------------------------------
# jitter


def _thread_sched(pid: int, tid: int | None = None) -> dict[str, Any] | None:
    """Policy, RT priority, nice, allowed CPUs and context switches of one thread (the main
    one by default), and the process's page faults, from /proc."""
    tid = pid if tid is None else tid
    try:
        st = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        f = st[st.rindex(")") + 2 :].split()  # f[0] is field 3 (state)
        status = Path(f"/proc/{pid}/task/{tid}/status").read_text().splitlines()
        proc = Path(f"/proc/{pid}/stat").read_text()
        pf = proc[proc.rindex(")") + 2 :].split()
    except (OSError, ValueError, IndexError):
        return None
    kv = {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in status)}
    policies = {0: "SCHED_OTHER", 1: "SCHED_FIFO", 2: "SCHED_RR", 3: "SCHED_BATCH", 5: "SCHED_IDLE"}
    return {
        "policy": policies.get(int(f[38]), f[38]),
        "rt_priority": int(f[37]),
        "nice": int(f[16]),
        "cpus_allowed": kv.get("Cpus_allowed_list"),
        "voluntary_ctxt_switches": int(kv.get("voluntary_ctxt_switches", 0)),
        "nonvoluntary_ctxt_switches": int(kv.get("nonvoluntary_ctxt_switches", 0)),
        "minflt": int(pf[7]),
        "majflt": int(pf[9]),
        "vm_locked_kib": int(kv.get("VmLck", "0 kB").split()[0]),
    }


def _delta(a: dict[str, Any] | None, b: dict[str, Any] | None) -> dict[str, int]:
    keys = ("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches", "minflt", "majflt")
    return {k: b[k] - a[k] for k in keys} if a and b else {}


def _window_bins(states: list[Any], before: int, key: str) -> dict[str, Any] | None:
    """A `/policy/state` → `loop` histogram's counts gained since state `before` (the window)."""
    if not states or before < 1:
        return None
    a, b = (
        x.get("loop", {}).get(key) if isinstance(x, dict) else None
        for x in (states[before - 1], states[-1])
    )
    if not isinstance(a, dict) or not isinstance(b, dict):
        return None
    counts = [int(y) - int(x) for x, y in zip(a["counts"], b["counts"], strict=True)]
    return {"upper_us": b["upper_us"], "counts": counts}


def rt_settings(a: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The node's parameters and rt_floor's flags for the asked real-time settings (the same
    for both, so the pair compares like with like)."""
    node = [
        "-p",
        f"sched_fifo_priority={a.fifo}",
        "-p",
        f"lock_memory={str(a.lock_memory).lower()}",
    ]
    floor = ["--sched-fifo-priority", str(a.fifo)]
    if a.cpus:
        node += ["-p", f"cpu_affinity=[{a.cpus}]"]
        floor += ["--cpu-affinity", a.cpus]
    if a.lock_memory:
        floor.append("--lock-memory")
    return node, floor


def stamp_phase(stamps_ns: list[int], period_ns: int) -> int:
    """One instant at the ticks' phase: the last stamp moved by the circular median of the
    stamps' phases around it (robust to a late tick, and to the phase wrapping at 0)."""
    ph = np.asarray(stamps_ns, dtype=np.int64) % period_ns
    d = (ph - ph[-1] + period_ns // 2) % period_ns - period_ns // 2
    return int(stamps_ns[-1] + np.median(d))


def wall_minus_monotonic_ns() -> int:
    """`CLOCK_REALTIME − CLOCK_MONOTONIC` now, from the tightest of a few paired reads."""
    best: tuple[int, int] | None = None
    for _ in range(20):
        m0 = time.monotonic_ns()
        w = time.time_ns()
        m1 = time.monotonic_ns()
        if best is None or m1 - m0 < best[0]:
            best = (m1 - m0, w - (m0 + m1) // 2)
    assert best is not None
    return best[1]


def inner_jitter(a: argparse.Namespace) -> None:
    """The node and the floor, paired: the floor's `duration` seconds are the node's measured
    window (it starts once the node walks and is fed), both at the same nice and real-time
    settings."""
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs
    from sim_bridge.bridge import BridgeIO, Topics, snapshot_to_messages
    from sim_bridge.sim import Sim

    logdir = Path(a.logdir)
    io = BridgeIO(int(os.environ["ROS_DOMAIN_ID"]), Topics(), rosout=False)
    state_reader = dds.Reader(
        io.dp, Topic(io.dp, dds.dds_topic_name("/policy/state"), msgs.String), dds.reliable_qos(64)
    )
    sim = Sim()
    snap0 = sim.read_sensors()
    period = sim.control_period_s
    p_ns = period * 1e9
    floor_out = Path(a.out).with_name("rt_floor.json")
    floor_out.unlink(missing_ok=True)
    quiet = wait_quiet(a.quiet_timeout)
    node_rt, floor_rt = rt_settings(a)
    node = Child("jitter_policy_node", node_argv("realtime") + node_rt, logdir)
    stop = threading.Event()
    fed: list[int] = []  # wall-clock ns of each publication (the feeder's phase)

    align: list[int] = []  # [wall-clock ns of one of the node's ticks], once known

    def feeder() -> None:
        k = 0
        nxt = time.monotonic()
        aligned = False
        while not stop.is_set():
            k += 1
            snap = dataclasses.replace(snap0, tick=k, time_ns=round(k * period * 1e9))
            m = snapshot_to_messages(snap)
            fed.append(time.time_ns())
            io.publish(m)
            nxt += period
            if align and not aligned:  # publish `feed_phase` before the node's deadlines
                aligned = True
                now_w = time.time_ns()
                target = align[0] - round(a.feed_phase_ms * 1e6)
                wait_ns = (target - now_w) % round(p_ns)
                nxt = time.monotonic() + wait_ns / 1e9
            time.sleep(max(0.0, nxt - time.monotonic()))

    th = threading.Thread(target=feeder, daemon=True)
    stamps: list[int] = []
    recv: list[int] = []
    states: list[dict[str, Any]] = []

    def collect() -> None:
        if not node.alive():
            raise SystemExit(f"policy_node exited:\n{node.tail()}")
        time.sleep(0.005)  # poll: a blocking WaitSet wait could hold the feeder thread
        for cmd in io.take_commands(0.0):
            stamps.append(msgs.ns_from_time(cmd.header.stamp))
            recv.append(time.monotonic_ns())
        for s in state_reader.take(0.0):
            try:
                states.append(json.loads(s.data))
            except json.JSONDecodeError:
                pass

    floor: Child | None = None
    sched0 = sched1 = fsched0 = None
    try:
        wait_matched(io, node)
        th.start()
        settle = time.monotonic() + 3.0  # stand-up, WALKING, caches warm
        phase_wall: int | None = None  # one of the node's ticks on the wall clock
        while time.monotonic() < settle:
            collect()
            if phase_wall is None and len(stamps) >= 50:
                phase_wall = stamp_phase(stamps[-40:], round(p_ns))
                if a.feed_phase_ms >= 0:
                    align.append(phase_wall)
        if phase_wall is None:
            raise SystemExit(f"policy_node published {len(stamps)} commands in 3 s of settling")
        # the floor's loops laid out around the node's tick on the monotonic clock (rt_floor's
        # doc: why)
        floor_align = (
            ["--align-monotonic-ns", str(phase_wall - wall_minus_monotonic_ns())]
            if a.floor_phase == "node"
            else []
        )
        floor = Child(
            "rt_floor",
            [
                str(FLOOR_BIN),
                "--period-s",
                str(period),
                "--duration-s",
                str(a.duration),
                "--out",
                str(floor_out),
                "--samples",
                str(floor_out.with_suffix(".samples.json")),
                *floor_rt,
                *floor_align,
            ],
            logdir,
        )
        probe = LoadProbe()
        t_start = time.time_ns()
        states_before = len(states)
        sched0 = _thread_sched(node.p.pid)
        time.sleep(0.2)
        fsched0 = _thread_sched(floor.p.pid)
        while floor.alive():
            collect()
            if time.monotonic() - settle > a.duration + 30:
                raise SystemExit("rt_floor still running 30 s after its duration")
        t_end = time.time_ns()
        sched1 = _thread_sched(node.p.pid)
        collect()
        load = probe.finish([node.p.pid, floor.p.pid])
    finally:
        stop.set()
        rss = rss_kib(node.p.pid)
        node.stop()
        if floor is not None:
            floor.stop()
    st = np.asarray(stamps, dtype=np.int64)
    rv = np.asarray(recv, dtype=np.int64)
    keep = (st >= t_start) & (st <= t_end)  # the floor's window
    st, rv = st[keep], rv[keep]
    dt = np.diff(st)
    err = np.abs(dt - p_ns)
    # where in the period the feeder's publication fell, before each tick's stamp
    fw = np.asarray(fed, dtype=np.int64)
    idx = np.searchsorted(fw, st[1:]) - 1
    ok = idx >= 0
    phase = np.where(ok, st[1:] - fw[np.maximum(idx, 0)], -1)
    near = ok & (phase < 2_000_000)  # the sensors arrived within 2 ms before the tick
    last = states[-1] if states else {}
    loop = last.get("loop", {}) if isinstance(last, dict) else {}
    res: dict[str, Any] = {
        "duration_s": a.duration,
        "period_s": period,
        "ticks": int(st.size),
        "period_error_us": stats_us(err),
        "receive_period_error_us": stats_us(np.abs(np.diff(rv) - p_ns)),
        "overruns_from_stamps": int(np.sum(dt > 2 * p_ns)),
        "node_loop_stats": loop,
        "node_tick_start_split": {
            "what": "per tick over the floor's window (the node's own bins, µs): how late the "
            "loop woke after its deadline, and how long the drain before the tick took; their "
            "sum is the tick's start error its stamp shows",
            "wake_late_us": _window_bins(states, states_before, "wake_late_us"),
            "drain_us": _window_bins(states, states_before, "drain_us"),
        },
        "node_mode_at_end": last.get("mode") if isinstance(last, dict) else None,
        "fed_samples": len(fed),
        "feed_phase_ms_asked": a.feed_phase_ms if a.feed_phase_ms >= 0 else None,
        "feeder_phase_us": {
            "what": "time from the feeder's publication to the node's next tick stamp "
            "(feed_phase_ms_asked: publications aligned that long before the node's deadlines; "
            "null: free-running, the phase set by when discovery ended)",
            **stats_us(phase[ok]),
            "ticks_with_sensors_within_2ms_before": int(near.sum()),
            "period_error_us_when_within_2ms": stats_us(err[near]),
            "period_error_us_otherwise": stats_us(err[ok & ~near]),
        },
        "node_rss_kib": rss[0] if rss else None,
        "settings": {
            "asked": {
                "sched_fifo_priority": a.fifo,
                "cpu_affinity": a.cpus or None,
                "lock_memory": a.lock_memory,
            },
            "node_in_force": last.get("realtime") if isinstance(last, dict) else None,
            "node_loop_thread": sched0,
            "floor_sleep_thread": fsched0,
        },
        "node_loop_thread_delta": _delta(sched0, sched1),
        "other_dds_processes": quiet,
        "load": load,
    }
    if floor_out.exists():
        res["floor"] = json.loads(floor_out.read_text())
        res["settings"]["floor_in_force"] = res["floor"].get("realtime", {}).get("summary")
        fs = res["floor"]["sleep"]["period_error_us"]
        ns = res["period_error_us"]
        res["node_over_floor"] = {
            "p50": ns["p50"] / fs["p50"] if fs.get("p50") else None,
            "p99": ns["p99"] / fs["p99"] if fs.get("p99") else None,
            "within_1.25x": bool(ns["p50"] <= 1.25 * fs["p50"] and ns["p99"] <= 1.25 * fs["p99"]),
        }
        # Two identical loops in the same window: how far apart identical code lands here.
        tw = res["floor"].get("sleep_twin", {}).get("period_error_us", {})
        if tw.get("p50") and tw.get("p99") and fs.get("p50") and fs.get("p99"):
            res["floor_twin_over_floor"] = {
                "what": "the floor's second, identical thread::sleep loop (half a period later) "
                "over the first: the spread two identical loops show in this run",
                "p50": tw["p50"] / fs["p50"],
                "p99": tw["p99"] / fs["p99"],
            }
        res["floor_phase"] = {
            "asked": a.floor_phase,
            "node_stamp_phase_wall_ns": phase_wall,
            "floor": res["floor"].get("phase"),
        }
        # The node's own wait without its work: node / this is the work's share, this / sleep
        # the wait mechanism's.
        ps = res["floor"].get("poll_then_sleep", {}).get("period_error_us", {})
        if ps.get("p50") and ps.get("p99"):
            res["node_over_poll_then_sleep"] = {
                "p50": ns["p50"] / ps["p50"],
                "p99": ns["p99"] / ps["p99"],
            }
    write_json(Path(a.out), res)
    np.save(Path(a.out).with_suffix(".npy"), err.astype(np.int64))
    io.close()
    ns = res["period_error_us"]
    fl = res.get("floor", {}).get("sleep", {}).get("period_error_us", {})
    log(
        f"jitter: node p50/p99 {ns['p50']:.0f}/{ns['p99']:.0f} us, sleep floor "
        f"{fl.get('p50', float('nan')):.0f}/{fl.get('p99', float('nan')):.0f} us; in force: "
        f"node {res['settings']['node_in_force']}, floor {res['settings'].get('floor_in_force')}"
    )


# ------------------------------------------------------------------------------------------
# lockstep


def inner_lockstep(a: argparse.Namespace) -> None:
    logdir = Path(a.logdir)
    out: dict[str, Any] = {"sim_seconds": a.sim_seconds, "runs": {}}
    probe = LoadProbe()
    own: list[int] = []
    for who in ("dds_echo", "policy_node"):
        peer = Child(
            f"lockstep_{who}",
            node_argv("lockstep")
            if who == "policy_node"
            else [str(ECHO_BIN), "--duration-s", str(a.timeout)],
            logdir,
        )
        stats_path = logdir / f"lockstep_bridge_{who}.stats.json"
        bridge = Child(
            f"lockstep_bridge_{who}",
            [
                sys.executable,
                "-m",
                "sim_bridge.cli",
                "--lockstep",
                "--duration",
                str(a.sim_seconds),
                "--policy",
                str(POLICY),
                "--no-rosout",
                "--stats-json",
                str(stats_path),
                "--wait-for-peer",
                "20",
            ],
            logdir,
        )
        own += [peer.p.pid, bridge.p.pid]
        rss_b: list[int] = []
        rss_p: list[int] = []
        peer_cpu = 0
        t0 = time.monotonic()
        try:
            while bridge.alive():
                if time.monotonic() - t0 > a.timeout:
                    raise SystemExit(
                        f"lockstep with {who}: bridge still running after {a.timeout} s"
                    )
                for pid, acc in ((bridge.p.pid, rss_b), (peer.p.pid, rss_p)):
                    r = rss_kib(pid)
                    if r is not None:
                        acc.append(r[0])
                peer_cpu = cpu_ns(peer.p.pid) or peer_cpu
                time.sleep(0.2)
            rc = bridge.p.wait()
            if rc != 0:
                raise SystemExit(f"bridge exited {rc}:\n{bridge.tail()}")
        finally:
            bridge.stop()
            peer.stop()
        st = json.loads(stats_path.read_text())
        out["runs"][who] = {
            "ticks": st["ticks"],
            "sim_time_s": st["sim_time_s"],
            "wall_time_s": st["wall_time_s"],
            "x_real_time": st["real_time_factor"],
            "lockstep_timeouts": st["lockstep_timeouts"],
            "peer_cpu_us_per_tick": peer_cpu / max(st["ticks"], 1) / 1e3,
            "commands_accepted": st["commands_accepted"],
            "bridge_rss_kib": {
                "max": max(rss_b, default=0),
                "median": int(np.median(rss_b or [0])),
            },
            f"{who}_rss_kib": {
                "max": max(rss_p, default=0),
                "median": int(np.median(rss_p or [0])),
            },
        }
        log(f"lockstep with {who}: {st['real_time_factor']:.1f}x real time")
    out["load"] = probe.finish(own)
    write_json(Path(a.out), out)


# ------------------------------------------------------------------------------------------


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="what", required=True)
    e = sub.add_parser("e2e")
    e.add_argument("--ticks", type=int, default=2000, help="timed ticks per block")
    e.add_argument("--warmup", type=int, default=200)
    e.add_argument("--blocks", type=int, default=2, help="blocks per responder (alternating)")
    e.add_argument("--timeout", type=float, default=0.2, help="per tick (s)")
    e.add_argument("--domain", type=int, default=61)
    j = sub.add_parser("jitter")
    j.add_argument("--duration", type=float, default=300.0, help="seconds")
    j.add_argument("--domain", type=int, default=62)
    j.add_argument("--fifo", type=int, default=0, help="SCHED_FIFO priority, node and floor")
    j.add_argument("--cpus", default="", help="CPU affinity, node loop and floor, e.g. 1")
    j.add_argument("--lock-memory", action="store_true", help="mlockall, node and floor")
    j.add_argument(
        "--feed-phase-ms",
        type=float,
        default=10.0,
        help="publish the sensors this long before the node's deadlines (default 10: mid-period;"
        " 0.5: just before the tick, the worst case; negative: free-running, the phase then set"
        " by when discovery ended)",
    )
    j.add_argument(
        "--floor-phase",
        choices=("node", "free"),
        default="node",
        help="node: the floor's loops laid out around the node's tick phase, each milliseconds "
        "from it and from the feed (default; a wake-up right after another one is faster on a "
        "VM); free: around the phase the floor starts at",
    )
    j.add_argument(
        "--quiet-timeout", type=float, default=30.0, help="wait for other DDS processes (s)"
    )
    lk = sub.add_parser("lockstep")
    lk.add_argument("--sim-seconds", type=float, default=40.0)
    lk.add_argument("--timeout", type=float, default=120.0, help="per run (s)")
    lk.add_argument("--domain", type=int, default=63)
    for s in (e, j, lk):
        s.add_argument("--out", required=True)
        s.add_argument("--logdir", default=str(REPO / "bench" / "results" / "logs"))
        s.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    Path(a.logdir).mkdir(parents=True, exist_ok=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    if a.inner:
        {"e2e": inner_e2e, "jitter": inner_jitter, "lockstep": inner_lockstep}[a.what](a)
        return
    args = [x for x in sys.argv[1:] if x != "--inner"]
    budget = {
        "e2e": 120 + a.blocks * 2 * (a.ticks + a.warmup) * 0.01 if a.what == "e2e" else 0,
        "jitter": a.duration + 120 if a.what == "jitter" else 0,
        "lockstep": 2 * a.timeout + 30 if a.what == "lockstep" else 0,
    }[a.what]
    run_in_netns(args, a.domain, budget)


if __name__ == "__main__":
    main()
