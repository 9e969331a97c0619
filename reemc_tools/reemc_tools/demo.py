"""Sim-in-the-loop demo: sim_bridge + policy_node + a scripted /cmd_vel sequence.

Starts the MuJoCo bridge and the Rust policy node (lockstep by default, `--realtime` for the wall
clock) inside a private network namespace, drives stand → forward 1.0 m/s → turn → side-step →
stop on /cmd_vel, records every topic into a rosbag2 MCAP, and prints a summary (distance walked,
tracking error per segment from /sim/ground_truth, falls, safety-state changes from
/policy/state) and writes it with a tracking plot into the output folder.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from reemc_tools import netns, stack
from reemc_tools.policy_state import transitions
from reemc_tools.topics import (
    DEFAULT_RECORD,
    KNOWN_TOPICS,
    ROOT,
    TRAINED_POLICY,
    default_policy,
    is_trained,
    load_contract,
)

FALL_HEIGHT_M = 0.7
RELAY_TOPIC = "/demo/joint_commands"


@dataclass(frozen=True)
class Segment:
    name: str
    duration_s: float
    command: tuple[float, float, float]  # vx, vy, yaw_rate
    publish: bool = True  # False: publish no /cmd_vel at all (the node's command goes stale)


SCRIPT: tuple[Segment, ...] = (
    Segment("stand", 4.0, (0.0, 0.0, 0.0)),  # includes the node's stand-up ramp (~2.5 s)
    Segment("forward", 10.0, (1.0, 0.0, 0.0)),
    Segment("turn", 6.0, (0.0, 0.0, 0.5)),
    Segment("side-step", 6.0, (0.0, 0.3, 0.0)),
    Segment("stop", 4.0, (0.0, 0.0, 0.0)),
)


def parse_script(text: str) -> tuple[Segment, ...]:
    """'name:duration:vx,vy,wz;...' (e.g. 'stand:4:0,0,0;walk:10:1,0,0'); a command 'none'
    publishes nothing on /cmd_vel for that segment (expected command: zero)."""
    out = []
    for part in text.split(";"):
        if not part.strip():
            continue
        name, dur, cmd = part.strip().split(":")
        if cmd.strip() == "none":
            out.append(Segment(name, float(dur), (0.0, 0.0, 0.0), publish=False))
            continue
        c = [float(v) for v in cmd.split(",")]
        if len(c) != 3:
            raise ValueError(f"segment {part!r}: command needs vx,vy,wz")
        out.append(Segment(name, float(dur), (c[0], c[1], c[2])))
    if not out:
        raise ValueError("empty script")
    return tuple(out)


def segment_at(script: Sequence[Segment], t: float) -> tuple[int, Segment]:
    acc = 0.0
    for i, s in enumerate(script):
        acc += s.duration_s
        if t < acc:
            return i, s
    return len(script) - 1, script[-1]


def segment_starts(script: Sequence[Segment]) -> list[float]:
    out, acc = [], 0.0
    for s in script:
        out.append(acc)
        acc += s.duration_s
    return out


# ---------------------------------------------------------------------------------------------
# summary (pure)


@dataclass
class Track:
    """What the demo keeps of a run (sim time in s)."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    z: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)  # base frame
    vy: list[float] = field(default_factory=list)
    wz: list[float] = field(default_factory=list)
    states: list[dict[str, Any]] = field(default_factory=list)

    def add_odometry(self, m: Any) -> None:
        from sim_bridge import msgs

        p, q = m.pose.pose.position, m.pose.pose.orientation
        self.t.append(msgs.ns_from_time(m.header.stamp) / 1e9)
        self.x.append(p.x)
        self.y.append(p.y)
        self.z.append(p.z)
        self.yaw.append(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        self.vx.append(m.twist.twist.linear.x)
        self.vy.append(m.twist.twist.linear.y)
        self.wz.append(m.twist.twist.angular.z)


def _sorted_track(tr: Track, t_end: float | None = None, states_in_sim_time: bool = False) -> Track:
    idx = sorted(
        (i for i in range(len(tr.t)) if t_end is None or tr.t[i] < t_end - 1e-9),
        key=lambda i: tr.t[i],
    )
    seen: set[float] = set()
    keep = []
    for i in idx:
        if tr.t[i] not in seen:  # lockstep republishes a tick's sample
            seen.add(tr.t[i])
            keep.append(i)
    states = tr.states
    if t_end is not None and states_in_sim_time:
        states = [s for s in states if s.get("time_s", 0.0) < t_end - 1e-9]
    out = Track(states=states)
    for f in ("t", "x", "y", "z", "yaw", "vx", "vy", "wz"):
        setattr(out, f, [getattr(tr, f)[i] for i in keep])
    return out


def summarize(
    track: Track,
    script: Sequence[Segment],
    settle_s: float = 1.0,
    t_end: float | None = None,
    states_in_sim_time: bool = False,
) -> dict[str, Any]:
    """Distance, tracking error per segment (skipping the first `settle_s` of each), falls and
    safety transitions; samples at or after `t_end` (sim s) are left out."""
    tr = _sorted_track(track, t_end, states_in_sim_time)
    n = len(tr.t)
    path = sum(math.hypot(tr.x[i + 1] - tr.x[i], tr.y[i + 1] - tr.y[i]) for i in range(n - 1))
    net = math.hypot(tr.x[-1] - tr.x[0], tr.y[-1] - tr.y[0]) if n else 0.0
    falls = sum(1 for i in range(1, n) if tr.z[i] < FALL_HEIGHT_M <= tr.z[i - 1]) + (
        1 if n and tr.z[0] < FALL_HEIGHT_M else 0
    )
    segs = []
    starts = segment_starts(script)
    for s, t0 in zip(script, starts, strict=True):
        lo, hi = t0 + min(settle_s, s.duration_s / 2), t0 + s.duration_s
        ii = [i for i in range(n) if lo <= tr.t[i] < hi]
        row: dict[str, Any] = {"name": s.name, "command": list(s.command), "samples": len(ii)}
        full = [i for i in range(n) if t0 <= tr.t[i] < hi]
        if full:  # over the whole segment, transient included
            a, b = full[0], full[-1]
            row["distance_m"] = math.hypot(tr.x[b] - tr.x[a], tr.y[b] - tr.y[a])
            row["forward_m"] = tr.x[b] - tr.x[a]
            row["yaw_change_rad"] = sum(
                math.remainder(tr.yaw[i + 1] - tr.yaw[i], math.tau) for i in range(a, b)
            )
            row["min_height_full_m"] = min(tr.z[i] for i in full)
        if ii:
            mean = [sum(v[i] for i in ii) / len(ii) for v in (tr.vx, tr.vy, tr.wz)]
            err = [
                math.sqrt(sum((v[i] - c) ** 2 for i in ii) / len(ii))
                for v, c in zip((tr.vx, tr.vy, tr.wz), s.command, strict=True)
            ]
            dx = tr.x[ii[-1]] - tr.x[ii[0]]
            dy = tr.y[ii[-1]] - tr.y[ii[0]]
            row.update(
                measured_mean=mean,
                rms_error=err,
                mean_abs_error=[abs(m - c) for m, c in zip(mean, s.command, strict=True)],
                displacement_m=math.hypot(dx, dy),
                min_height_m=min(tr.z[i] for i in ii),
            )
        segs.append(row)
    trs = transitions(tr.states)
    modes = [s.get("mode") for s in tr.states]
    return {
        "sim_time_s": tr.t[-1] - tr.t[0] if n else 0.0,
        "ground_truth_samples": n,
        "distance_walked_m": path,
        "net_displacement_m": net,
        "final_position": [tr.x[-1], tr.y[-1]] if n else None,
        "min_height_m": min(tr.z) if n else None,
        "falls": falls,
        "segments": segs,
        "transitions": trs,
        "fall_transitions": [
            t for t in trs if (t.get("reason") or {}).get("kind") in ("fall", "base_too_low")
        ],
        "final_mode": modes[-1] if modes else None,
        "final_state": tr.states[-1] if tr.states else None,
    }


def format_summary(s: dict[str, Any], policy: Path, trained: bool) -> str:
    lines = [
        "=" * 78,
        f"policy: {policy}" + ("" if trained else "   *** NOT A TRAINED POLICY ***"),
        f"sim time {s['sim_time_s']:.2f} s, distance walked {s['distance_walked_m']:.2f} m "
        f"(net {s['net_displacement_m']:.2f} m), min base height {s['min_height_m']:.3f} m, "
        f"falls {s['falls']}",
        f"{'segment':10s} {'cmd vx vy wz':>18s} {'measured mean':>20s} {'rms err':>20s}",
    ]
    for r in s["segments"]:
        c = " ".join(f"{v:5.2f}" for v in r["command"])
        if "measured_mean" in r:
            m = " ".join(f"{v:6.2f}" for v in r["measured_mean"])
            e = " ".join(f"{v:6.2f}" for v in r["rms_error"])
        else:
            m = e = "(no data)"
        lines.append(f"{r['name']:10s} {c:>18s} {m:>20s} {e:>20s}")
    lines.append("safety transitions (/policy/state):")
    for t in s["transitions"]:
        reason = (t.get("reason") or {}).get("kind", "?")
        lines.append(f"  t={t.get('at', 0.0):7.3f} s  {t.get('from')} -> {t.get('to')}  ({reason})")
    if not s["transitions"]:
        lines.append("  (none seen)")
    lines.append(f"final mode: {s['final_mode']}")
    lines.append("=" * 78)
    return "\n".join(lines)


def plot(
    track: Track, script: Sequence[Segment], path: Path, title: str, t_end: float | None = None
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = _sorted_track(track, t_end)
    starts = segment_starts(script)

    def cmd(i: int) -> list[float]:
        return [segment_at(script, t)[1].command[i] for t in tr.t]

    fig, ax = plt.subplots(5, 1, figsize=(10, 12), constrained_layout=True)
    for k, (lab, v) in enumerate(
        (("vx (m/s)", tr.vx), ("vy (m/s)", tr.vy), ("yaw rate (rad/s)", tr.wz))
    ):
        ax[k].plot(tr.t, v, label="measured (ground truth, base frame)", lw=0.8)
        ax[k].plot(tr.t, cmd(k), label="command (script)", lw=1.5)
        ax[k].set_ylabel(lab)
    ax[0].legend(loc="upper right", fontsize=8)
    ax[3].plot(tr.t, tr.z, lw=0.8)
    ax[3].axhline(FALL_HEIGHT_M, color="r", ls="--", lw=0.8)
    ax[3].set_ylabel("base z (m)")
    for a in ax[:4]:
        for s, t0 in zip(script, starts, strict=True):
            a.axvline(t0, color="0.7", lw=0.5)
            a.text(t0, a.get_ylim()[1], s.name, fontsize=7, va="top")
        a.set_xlabel("sim time (s)")
    ax[4].plot(tr.x, tr.y)
    ax[4].set_aspect("equal", adjustable="datalim")
    ax[4].set_xlabel("x (m)")
    ax[4].set_ylabel("y (m)")
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# the run (DDS; inside the namespace)


def _twist(c: Sequence[float]) -> Any:
    from sim_bridge import msgs

    return msgs.Twist(
        linear=msgs.Vector3(x=c[0], y=c[1], z=0.0), angular=msgs.Vector3(x=0.0, y=0.0, z=c[2])
    )


def run(a: argparse.Namespace) -> int:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds

    from reemc_tools.bag import BagWriter, Recorder, use_recorder_cyclone_config

    policy = Path(a.policy) if a.policy else default_policy()
    trained = is_trained(policy)
    why = "" if (TRAINED_POLICY / "policy.json").exists() else f"; {TRAINED_POLICY.name} missing"
    banner = (
        f"POLICY {policy}"
        if trained
        else f"*** POLICY {policy}: NOT TRAINED (no training steps in its provenance{why}) "
        "— the robot will not walk ***"
    )
    print("#" * 78 + "\n" + banner + "\n" + "#" * 78, flush=True)
    if a.viewer and not os.environ.get("DISPLAY"):
        print("--viewer needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    out = Path(a.out or ROOT / "out" / time.strftime("demo_%Y%m%d_%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "netns.pid").write_text(str(os.getpid()))
    script = parse_script(a.script) if a.script else SCRIPT
    total = sum(s.duration_s for s in script)
    if a.interactive:  # the user drives with launch_scripts/teleop --join OUT
        a.realtime = True
        total = a.duration or 0.0
        script = (Segment("teleop", total or 1e9, (0.0, 0.0, 0.0)),)
    elif a.duration:
        total = a.duration
    # the bridge and the node get the plain loopback config: their environment is taken now
    procs = stack.Stack(stack.child_env())
    use_recorder_cyclone_config(out)
    dds_note = dds.configure_cyclone()
    where = "private namespace (lo only)" if netns.in_private_netns() else "HOST namespace"
    print(
        f"network: {where}, DDS {dds_note}, ROS_DOMAIN_ID={dds.domain_id_from_env()}",
        flush=True,
    )
    mode = "realtime" if a.realtime else "lockstep"
    node_cmd = stack.node_argv(policy, mode, ["base_height_topic=/sim/ground_truth"])
    # Lockstep: the node answers on RELAY_TOPIC and the demo forwards each answer to the bridge
    # after publishing the /cmd_vel for the next tick, so every command change lands on the tick
    # the script says (the node takes a Twist's time from its arrival) and two runs with one
    # seed are identical; it also keeps the bridge from outrunning the recorder.
    relay = not a.realtime
    if relay:
        node_cmd += ["-p", f"joint_commands_topic={RELAY_TOPIC}"]
    for p in a.param:
        node_cmd += ["-p", p]
    bridge_cmd = stack.bridge_argv(
        "--seed",
        str(a.seed),
        "--policy",
        str(policy),
        "--stats-json",
        str(out / "bridge_stats.json"),
        "--wait-for-peer",
        "30",
    )
    # No --duration: the demo ends the run itself once its recorder has seen the last tick. (A
    # bridge that exits on its own takes its writers with it, and Cyclone drops the best-effort
    # samples a lagging recorder has not processed yet: the bag would lose its tail.)
    dt_ns = round(load_contract(policy)["control_period_s"] * 1e9)
    if not a.realtime:
        bridge_cmd.append("--lockstep")
    if relay and total:  # the demo is the bridge's only peer: a long answer timeout is safe
        bridge_cmd += ["--ticks", str(round(total * 1e9 / dt_ns)), "--lockstep-timeout", "5"]
    if a.viewer:
        bridge_cmd.append("--viewer")
    for b in a.bridge_arg:
        bridge_cmd.append(b)

    dp = dds.make_participant(dds.domain_id_from_env())
    track = Track()
    lock = threading.Lock()
    sim_t = [0.0]

    def on_message(topic: str, m: Any, _t: int) -> None:
        with lock:
            if topic == "/sim/ground_truth":
                track.add_odometry(m)
                sim_t[0] = max(sim_t[0], track.t[-1])
            elif topic == "/policy/state":
                with contextlib.suppress(ValueError):
                    track.states.append(json.loads(m.data))

    bag = None if a.no_bag else BagWriter(out / "bag")
    specs = [KNOWN_TOPICS[t] for t in DEFAULT_RECORD] + [KNOWN_TOPICS["/rosout"]]
    if bag is None:
        specs = [KNOWN_TOPICS[t] for t in ("/sim/ground_truth", "/policy/state")]
        bag = _NullBag()
    rec = Recorder(dp, bag, specs, on_message=on_message)  # type: ignore[arg-type]
    cmd_w = DataWriter(
        dp,
        Topic(dp, dds.dds_topic_name("/cmd_vel"), _twist((0, 0, 0)).__class__),
        qos=dds.reliable_qos(),
    )
    # The bridge waits (lockstep) for the node's command writer before tick 0; starting the node
    # only once the recorder has matched the bridge's writers keeps tick 0 in the bag.
    # own sessions, tied to this process, ended whole (stack, proctree; issue 15.2)
    stop_kw: dict[str, Any] = {"stop_signal": signal.SIGINT, "stop_timeout_s": 5.0}
    bridge = procs.bridge(bridge_cmd, out / "sim_bridge.log", **stop_kw)
    if not rec.wait_matched(["/sim/ground_truth"], 30.0):
        print("warning: the recorder saw no bridge writers within 30 s", flush=True)
    from sim_bridge import msgs

    raw = (
        dds.Reader(
            dp, Topic(dp, dds.dds_topic_name(RELAY_TOPIC), msgs.JointState), dds.reliable_qos(1000)
        )
        if relay
        else None
    )
    cmd_w.write(_twist(script[0].command))
    node = procs.node(node_cmd, out / "policy_node.log", **stop_kw)
    relay_w = None
    relay_matched = False
    if raw is not None:
        end = time.monotonic() + 30.0
        while raw.matched_writers() == 0 and time.monotonic() < end and node.poll() is None:
            time.sleep(0.02)
        # only now a /joint_commands writer exists: the bridge starts tick 0
        relay_w = DataWriter(
            dp,
            Topic(dp, dds.dds_topic_name("/joint_commands"), msgs.JointState),
            qos=dds.reliable_qos(),
        )
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    t_wall = time.monotonic()
    last_seg = -1
    rc = 0
    try:
        while bridge.poll() is None and not stop.is_set():
            with lock:
                t_now, n_gt = sim_t[0], len(track.t)
            if total and not relay and t_now >= total:  # lockstep ends by the bridge's --ticks
                break
            if n_gt == 0 and time.monotonic() - t_wall > 60.0:
                print(f"no /sim/ground_truth within 60 s; see {out}/*.log", flush=True)
                rc = 1
                break
            if node.poll() is not None:
                print(f"policy_node exited ({node.returncode}); see {out}/policy_node.log")
                rc = 1
                break
            if raw is not None and relay_w is not None:
                if not relay_matched:  # a sample written before the match would be lost
                    relay_matched = relay_w.get_publication_matched_status().current_count > 0
                    time.sleep(0.002)
                    continue
                for c in raw.take(0.005, 64):
                    t_next = (msgs.ns_from_time(c.header.stamp) + dt_ns) / 1e9
                    if total and t_next >= total - 1e-9:
                        # the last tick: let the recorder catch up before the bridge (--ticks)
                        # steps once more and exits, taking its writers with it
                        rec.wait_idle(idle_s=0.05, max_s=3.0)
                        relay_w.write(c)
                        continue
                    i, seg = segment_at(script, t_next)
                    if i != last_seg:
                        print(
                            f"t={t_next:6.2f} s  {seg.name:10s} cmd_vel {seg.command}", flush=True
                        )
                        last_seg = i
                    if seg.publish:
                        cmd_w.write(_twist(seg.command))
                    relay_w.write(c)
                continue
            with lock:
                t = sim_t[0]
            i, seg = segment_at(script, t)
            if a.interactive:
                if last_seg < 0:
                    print(
                        f"interactive: drive with `launch_scripts/teleop --join {out}` "
                        "in another terminal; Ctrl-C here to stop",
                        flush=True,
                    )
                    last_seg = 0
                time.sleep(0.05)
                continue
            if i != last_seg:
                print(f"t={t:6.2f} s  {seg.name:10s} cmd_vel {seg.command}", flush=True)
                last_seg = i
            if seg.publish:
                cmd_w.write(_twist(seg.command))
            time.sleep(0.002 if not a.realtime else 0.02)
        if a.realtime:  # stop the node before its sensors stop (else it ends in DAMPING)
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)
        if bridge.poll() is None:
            bridge.send_signal(signal.SIGINT)
        brc = bridge.wait(timeout=30)
        if brc != 0 and not stop.is_set():
            print(f"sim_bridge exited {brc}; see {out}/sim_bridge.log")
            rc = 1
        time.sleep(0.3)
    finally:
        procs.stop()  # the node, then the bridge
        rec.wait_idle()
        rec.close()
    wall = time.monotonic() - t_wall
    drops = netns.udp_receive_errors() if netns.in_private_netns() else 0
    if drops:
        print(f"warning: {drops} UDP datagrams dropped for full socket buffers in this run")
    with lock:
        if not track.t:
            print(f"no ground truth received; see {out}/*.log")
            return 1
        s = summarize(track, script, t_end=total or None, states_in_sim_time=not a.realtime)
        s.update(
            policy=str(policy),
            trained_policy=trained,
            mode=mode,
            wall_time_s=wall,
            seed=a.seed,
            bag=None if a.no_bag else str(out / "bag"),
        )
        if isinstance(bag, BagWriter):
            s["bag_message_counts"] = dict(bag.counts)
        text = format_summary(s, policy, trained)
        plot(track, script, out / "tracking.png", f"{policy.name} ({mode})", t_end=total or None)
    (out / "summary.json").write_text(json.dumps(s, indent=1))
    (out / "summary.txt").write_text(text + "\n")
    print(text)
    stale = [
        t for t in s["transitions"] if (t.get("reason") or {}).get("kind", "").startswith("stale")
    ]
    if stale and a.realtime:
        print(
            "note: sensors went stale in real time — the bridge fell behind the wall clock (a "
            "loaded machine?). Lockstep (the default) is immune; or pass -p sensor_timeout_s=0.3."
        )
    print(f"wall time {wall:.1f} s (x{s['sim_time_s'] / max(wall, 1e-9):.1f} real time)")
    print(f"output: {out}/ (bag/, tracking.png, summary.json, summary.txt, *.log)")
    if not trained:
        print(banner)
    return rc


class _NullBag:
    counts: dict[str, int]

    def __init__(self) -> None:
        self.counts = {}

    def add_topic(self, *_: Any) -> None:
        pass

    def write(self, *_: Any) -> None:
        pass

    def close(self) -> None:
        pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--realtime", action="store_true", help="wall-clock pacing (default lockstep)")
    p.add_argument(
        "--policy",
        help=f"policy folder (default {TRAINED_POLICY.relative_to(ROOT)}, else random)",
    )
    p.add_argument("--viewer", action="store_true", help="MuJoCo viewer (needs DISPLAY)")
    p.add_argument("--out", help="output folder (default out/demo_<time>)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=0.0, help="cut the script short (sim s)")
    p.add_argument("--no-bag", action="store_true", help="do not record a bag")
    p.add_argument(
        "--script", help="command segments 'name:seconds:vx,vy,wz;...' (default: the demo's)"
    )
    p.add_argument(
        "--interactive",
        action="store_true",
        help="real time, no script: drive with `launch_scripts/teleop --join OUT`",
    )
    p.add_argument("--param", "-p", action="append", default=[], help="policy_node NAME=VALUE")
    p.add_argument("--bridge-arg", action="append", default=[], help="extra sim_bridge arg")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    netns.reexec_in_netns()
    return run(a)


if __name__ == "__main__":
    sys.exit(main())
