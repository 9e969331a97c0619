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
* jitter: `policy_node --mode realtime` at the contract period fed at 50 Hz; the period error is
  taken from the stamps the node writes on `/joint_commands` right after each tick; overruns
  from the node's `/policy/state`; `rt_floor` (OS timer floor: nanosleep and mio poll loops)
  runs for the same duration alongside.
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
from common import REPO, LoadProbe, cpu_ns, rss_kib, stats_us, write_json  # noqa: E402

TARGET = REPO / "target" / "release"
NODE_BIN = TARGET / "policy_node"
ECHO_BIN = TARGET / "dds_echo"
FLOOR_BIN = TARGET / "rt_floor"
POLICY = REPO / "weights" / "random_init"
# run the policy whatever the robot does (a random policy falls; the node would go DAMPING)
NODE_PARAMS = ["-p", "max_tilt_rad=3.2", "-p", "stand_ramp_s=0.5", "-p", "stand_settle_s=0.2"]


def log(msg: str) -> None:
    print(f"[dds_bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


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


def inner_jitter(a: argparse.Namespace) -> None:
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
    floor_out = Path(a.out).with_name("rt_floor.json")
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
        ],
        logdir,
    )
    node = Child("jitter_policy_node", node_argv("realtime"), logdir)
    stop = threading.Event()
    fed = [0]

    def feeder() -> None:
        k = 0
        nxt = time.monotonic()
        while not stop.is_set():
            k += 1
            snap = dataclasses.replace(snap0, tick=k, time_ns=round(k * period * 1e9))
            io.publish(snapshot_to_messages(snap))
            fed[0] = k
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))

    probe = LoadProbe()
    th = threading.Thread(target=feeder, daemon=True)
    stamps: list[int] = []
    recv: list[int] = []
    states: list[dict[str, Any]] = []
    try:
        wait_matched(io, node)
        th.start()
        end = time.monotonic() + a.duration + 3.0  # + stand-up
        while time.monotonic() < end:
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
    finally:
        stop.set()
        rss = rss_kib(node.p.pid)
        node.stop()
        try:
            floor.p.wait(timeout=a.duration + 30)
        except subprocess.TimeoutExpired:
            pass
        floor.stop()
    load = probe.finish([node.p.pid, floor.p.pid])
    st = np.asarray(stamps, dtype=np.int64)
    rv = np.asarray(recv, dtype=np.int64)
    skip = int(3.0 / period)  # stand-up and start
    st, rv = st[skip:], rv[skip:]
    dt = np.diff(st)
    p_ns = period * 1e9
    last = states[-1] if states else {}
    loop = last.get("loop", {}) if isinstance(last, dict) else {}
    res: dict[str, Any] = {
        "duration_s": a.duration,
        "period_s": period,
        "ticks": int(st.size),
        "period_error_us": stats_us(np.abs(dt - p_ns)),
        "receive_period_error_us": stats_us(np.abs(np.diff(rv) - p_ns)),
        "overruns_from_stamps": int(np.sum(dt > 2 * p_ns)),
        "node_loop_stats": loop,
        "node_mode_at_end": last.get("mode") if isinstance(last, dict) else None,
        "fed_samples": fed[0],
        "node_rss_kib": rss[0] if rss else None,
        "load": load,
    }
    if floor_out.exists():
        res["floor"] = json.loads(floor_out.read_text())
    write_json(Path(a.out), res)
    np.save(Path(a.out).with_suffix(".npy"), np.abs(dt - p_ns).astype(np.int64))
    io.close()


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
        "jitter": a.duration + 90 if a.what == "jitter" else 0,
        "lockstep": 2 * a.timeout + 30 if a.what == "lockstep" else 0,
    }[a.what]
    run_in_netns(args, a.domain, budget)


if __name__ == "__main__":
    main()
