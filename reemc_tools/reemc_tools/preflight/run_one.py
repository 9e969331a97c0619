"""One preflight scenario: sim_bridge (scenario mode) + policy_node over DDS, in lockstep.

Runs *inside* a private network namespace (the runner starts it with `unshare -n`, loopback up
and its own ROS_DOMAIN_ID) and refuses to run anywhere else. The bridge plays the scenario's
variant, command script, pushes and faults itself; this process only starts the two programs,
listens (it writes nothing on DDS), records a bag and writes what it saw into the run folder:

- `track.npz`: ground truth per tick (t, position, orientation, base-frame twist) and the joint
  positions from /joint_states (for the filmstrip replay);
- `run.json`: the /policy/state payloads, the bridge's statistics, both exit codes;
- `bag/` (with `--bag`), `sim_bridge.log`, `policy_node.log`.

Exit status: 0 the run completed (whatever the robot did), 2 the setup is broken (a program
refused to start, no ground truth arrived), 3 not in a private network namespace.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from reemc_tools import netns, stack
from reemc_tools.topics import DEFAULT_RECORD, KNOWN_TOPICS

#: a fallen robot is left this long (sim s) before the run is cut short
AFTER_FALL_S = 1.0
FALL_HEIGHT_M = 0.7


class _NullBag:
    def __init__(self) -> None:
        self.counts: dict[str, int] = {}

    def add_topic(self, *_: Any) -> None:
        pass

    def write(self, *_: Any) -> None:
        pass

    def close(self) -> None:
        pass


class Track:
    """What the listener keeps (thread-safe appends from DDS listener callbacks)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.gt: list[tuple[float, ...]] = []
        self.joints: list[tuple[float, list[str], list[float]]] = []
        self.states: list[dict[str, Any]] = []
        self.sim_t = 0.0
        self.fell_at: float | None = None

    def on_message(self, topic: str, m: Any, _t: int) -> None:
        from sim_bridge import msgs

        with self.lock:
            if topic == "/sim/ground_truth":
                t = msgs.ns_from_time(m.header.stamp) / 1e9
                p, q = m.pose.pose.position, m.pose.pose.orientation
                v, w = m.twist.twist.linear, m.twist.twist.angular
                self.gt.append((t, p.x, p.y, p.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z))
                self.sim_t = max(self.sim_t, t)
                if p.z < FALL_HEIGHT_M and self.fell_at is None:
                    self.fell_at = t
            elif topic == "/joint_states":
                t = msgs.ns_from_time(m.header.stamp) / 1e9
                self.joints.append((t, list(m.name), list(m.position)))
            elif topic == "/policy/state":
                with contextlib.suppress(ValueError):
                    self.states.append(json.loads(m.data))


def save_track(tr: Track, path: Path) -> None:
    import numpy as np

    with tr.lock:
        gt = np.asarray(tr.gt, dtype=np.float64).reshape(-1, 14)
        names = tr.joints[0][1] if tr.joints else []
        js = [(t, q) for t, n, q in tr.joints if n == names and len(q) == len(names)]
    np.savez_compressed(
        path,
        t=gt[:, 0],
        pos=gt[:, 1:4],
        quat=gt[:, 4:8],
        lin_vel_base=gt[:, 8:11],
        ang_vel_base=gt[:, 11:14],
        joint_t=np.asarray([t for t, _ in js], dtype=np.float64),
        joint_q=np.asarray([q for _, q in js], dtype=np.float64).reshape(len(js), len(names)),
        joint_names=np.asarray(names, dtype=str),
    )


#: the bridge program (a test may put a stand-in here: `python -m <module>`)
BRIDGE_MODULE_ENV = "REEMC_PREFLIGHT_BRIDGE"


def bridge_argv(a: argparse.Namespace, out: Path) -> list[str]:
    module = os.environ.get(BRIDGE_MODULE_ENV) or stack.BRIDGE_MODULE
    return stack.bridge_argv(
        "--lockstep",
        "--scenario",
        str(a.battery),
        "--scenario-name",
        a.scenario,
        "--policy",
        str(a.policy),
        "--stats-json",
        str(out / "bridge_stats.json"),
        "--wait-for-peer",
        "30",
        "--lockstep-timeout",
        str(a.lockstep_timeout),
        *a.bridge_arg,
        module=module,
    )


#: the node answers here; this process relays each answer to the bridge's /joint_commands once
#: it has seen that tick's ground truth (the demo's relay, reemc_tools.demo): the bridge cannot
#: outrun the listener, so no tick is lost (a bridge running 20x real time otherwise leaves a
#: Python listener behind, and Cyclone drops what it had not taken when the bridge exits)
RELAY_TOPIC = "/preflight/joint_commands"


def node_argv(a: argparse.Namespace) -> list[str]:
    params = [
        "base_height_topic=/sim/ground_truth",
        f"joint_commands_topic={RELAY_TOPIC}",
        # the battery asks whether the policy holds with the IMU mounted up to 3 deg off;
        # the node's start-up check (imu_check.rs) would refuse those walks by design
        "imu_mount_check=off",
        *a.param,
    ]
    return stack.node_argv(a.policy, "lockstep", params)


def run(a: argparse.Namespace) -> int:
    if not netns.in_private_netns():
        print("run_one: not inside a private network namespace; refusing to start DDS")
        return 3
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    from reemc_tools.bag import BagWriter, Recorder, use_recorder_cyclone_config

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    # the environment is taken before the recorder's DDS configuration changes this process's;
    # each is asked to stop with SIGINT, and given 5 s (the bridge 30 s when the run ends)
    procs = stack.Stack(stack.child_env())
    stop_kw: dict[str, Any] = {"stop_signal": signal.SIGINT, "stop_timeout_s": 5.0}
    use_recorder_cyclone_config(out)
    dds.configure_cyclone()
    dp = dds.make_participant(dds.domain_id_from_env())
    tr = Track()
    wanted = ("/sim/ground_truth", "/policy/state", "/joint_states")
    bag: Any = BagWriter(out / "bag") if a.bag else _NullBag()
    recorders = [Recorder(dp, bag, [KNOWN_TOPICS[t] for t in wanted], on_message=tr.on_message)]
    if a.bag:  # the rest raw, without decoding
        rest = [t for t in DEFAULT_RECORD if t not in wanted] + ["/rosout"]
        recorders.append(Recorder(dp, bag, [KNOWN_TOPICS[t] for t in rest]))
    answers = dds.Reader(
        dp, Topic(dp, dds.dds_topic_name(RELAY_TOPIC), msgs.JointState), dds.reliable_qos(1000)
    )
    info: dict[str, Any] = {"scenario": a.scenario, "cut_short_after_fall": False}
    rc = 0
    relay_waits = 0
    wall0 = time.monotonic()
    bridge = procs.bridge(bridge_argv(a, out), out / "sim_bridge.log", **stop_kw)
    node: stack.Proc | None = None
    try:
        # the bridge's writers matched before the node exists: tick 0 reaches the listener
        matched = False
        end = time.monotonic() + 30.0
        while not matched and bridge.poll() is None and time.monotonic() < end:
            matched = recorders[0].wait_matched(["/sim/ground_truth"], 0.05)
        if bridge.poll() is not None or not matched:
            info["error"] = f"sim_bridge did not start (exit {bridge.poll()})"
            return 2
        node = procs.node(node_argv(a), out / "policy_node.log", **stop_kw)
        end = time.monotonic() + 30.0
        while answers.matched_writers() == 0 and time.monotonic() < end and node.poll() is None:
            time.sleep(0.01)
        # only now a /joint_commands writer exists: the bridge starts tick 0
        relay = DataWriter(
            dp,
            Topic(dp, dds.dds_topic_name("/joint_commands"), msgs.JointState),
            qos=dds.reliable_qos(),
        )
        while relay.get_publication_matched_status().current_count == 0:
            if bridge.poll() is not None or time.monotonic() > end:
                break
            time.sleep(0.005)
        while bridge.poll() is None:
            if node.poll() is not None:
                info["error"] = f"policy_node exited {node.returncode} during the run"
                rc = 2 if not tr.gt else 1
                break
            for c in answers.take(0.01, 64):
                t_k = msgs.ns_from_time(c.header.stamp) / 1e9
                wait_end = time.monotonic() + 1.0
                while time.monotonic() < wait_end:
                    with tr.lock:
                        if tr.sim_t >= t_k - 1e-9:
                            break
                    time.sleep(0.0005)
                else:
                    relay_waits += 1
                relay.write(c)
            with tr.lock:
                n_gt, fell_at, now = len(tr.gt), tr.fell_at, tr.sim_t
            if n_gt == 0 and time.monotonic() - wall0 > 60.0:
                info["error"] = "no /sim/ground_truth within 60 s"
                rc = 2
                break
            if fell_at is not None and now - fell_at >= AFTER_FALL_S and a.cut_after_fall:
                info["cut_short_after_fall"] = True
                break
        info["bridge_rc"] = bridge.stop(timeout_s=30.0)
        if info["bridge_rc"] not in (0, -signal.SIGINT) and rc == 0:
            info["error"] = f"sim_bridge exited {info['bridge_rc']}"
            rc = 2 if not tr.gt else 1
    finally:
        rcs = procs.stop()  # the node, then the bridge
        if node is not None:
            info["node_rc"] = rcs[stack.NODE]
        for r in recorders:
            r.wait_idle(idle_s=0.2, max_s=5.0)
        for r in recorders:
            r.close()
        info["wall_s"] = time.monotonic() - wall0
        info["relay_waits"] = relay_waits
        info["udp_receive_errors"] = netns.udp_receive_errors()
        stats_path = out / "bridge_stats.json"
        if stats_path.exists():
            with contextlib.suppress(ValueError):
                info["bridge_stats"] = json.loads(stats_path.read_text())
        with tr.lock:
            info["states"] = list(tr.states)
        save_track(tr, out / "track.npz")
        (out / "run.json").write_text(json.dumps(info, indent=1))
    return rc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="preflight-run-one", description=__doc__.split("\n\n")[0])
    p.add_argument("--battery", type=Path, required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--bag", action="store_true", help="record every topic into out/bag")
    p.add_argument("--no-cut-after-fall", dest="cut_after_fall", action="store_false")
    # long: a tick the bridge steps without the node's answer breaks determinism, and the run
    # has its own wall-clock limit (the runner's)
    p.add_argument("--lockstep-timeout", type=float, default=10.0)
    p.add_argument("--param", "-p", action="append", default=[], help="policy_node NAME=VALUE")
    p.add_argument("--bridge-arg", action="append", default=[], help="extra sim_bridge arg")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
