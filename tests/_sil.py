"""Helpers for the sim-in-the-loop tests (bridge + Rust node over DDS, inside `unshare -n`).

The namespace plumbing (`run_in_netns`, `_assert_netns`, `Bridge`) is test_bridge_dds's; this
adds the Rust node as a process and an observer participant that only reads (it must not write
/joint_commands: the bridge takes any such writer for the node).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from reemc_tools import stack

# the one default policy, in reemc_tools (re-exported for the tests)
from reemc_tools.topics import RANDOM_POLICY as RANDOM_POLICY
from reemc_tools.topics import TRAINED_POLICY as TRAINED_POLICY

import test_bridge_dds as h

ROOT = Path(__file__).resolve().parent.parent

run_in_netns = h.run_in_netns
assert_netns = h._assert_netns
Bridge = h.Bridge


def demo_argv(out: Path, policy: Path | str) -> list[str]:
    """The sim-in-loop demo's command line (more options go after it)."""
    return [sys.executable, "-m", "reemc_tools.demo", "--out", str(out), "--policy", str(policy)]


DEBUG_TARGET = ROOT / "target" / "debug"


def build_debug_node(examples: bool = False) -> None:
    """The debug `policy_node` (with `examples`, its examples too) the node-level tests run."""
    need = [DEBUG_TARGET / "policy_node"]
    need += [DEBUG_TARGET / "examples" / "replay"] if examples else []
    if not all(p.exists() for p in need):
        cmd = ["cargo", "build", "-p", "policy_node", "--bins"]
        subprocess.run(cmd + (["--examples"] if examples else []), cwd=ROOT, check=True)


def run_file_in_netns(file: str, flag: str, domain: int, timeout_s: float = 120.0) -> None:
    """Run `python FILE FLAG` inside `unshare -n` with loopback up (nothing leaves the host) in
    ROS_DOMAIN_ID `domain`; its output is shown, and it must exit 0 having printed INNER OK."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_DISTRO="jazzy")
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    r = subprocess.run(
        [
            "unshare",
            "-n",
            "bash",
            "-c",
            f"ip link set lo up && exec {sys.executable} {file} {flag}",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    sys.stdout.write(r.stdout[-6000:])
    sys.stderr.write(r.stderr[-6000:])
    assert r.returncode == 0, (
        f"inner DDS test {flag} of {Path(file).name} failed (rc {r.returncode})"
    )
    assert "INNER OK" in r.stdout


def node_binary() -> Path:
    """The node the tests run (`stack.node_binary`), built (debug) when there is none."""
    return stack.node_binary(build=True)


class NodeProc:
    """policy_node as a subprocess (`stack.Stack`) with its log in a temp file.

    `policy` or `mode` None leaves that flag out; `flags` and `ros_args` go to
    `stack.node_argv`; `binary` (default `node_binary()`), `log_path` (default a temp file),
    `cwd`, `env` (default: ROS_DISTRO and RUST_LOG set, `stack.child_env`) and how long `stop`
    waits after SIGTERM before it ends the tree, for the tests that need their own."""

    def __init__(
        self,
        policy: Path | None,
        mode: str | None,
        *params: str,
        flags: Sequence[str] = (),
        ros_args: Sequence[str] = (),
        binary: Path | None = None,
        log_path: Path | None = None,
        cwd: Path | None = None,
        env: Mapping[str, str] | None = None,
        stop_timeout_s: float = 10.0,
    ) -> None:
        if log_path is None:
            log_path = Path(tempfile.mkdtemp(prefix="policy_node_test_")) / "node.log"
        self.dir = log_path.parent
        self.log_path = log_path
        cmd = stack.node_argv(
            policy,
            mode,
            params,
            flags=flags,
            ros_args=ros_args,
            binary=node_binary() if binary is None else binary,
        )
        self.stack = stack.Stack(stack.child_env(rust_log="force") if env is None else env, cwd)
        self.node = self.stack.node(cmd, log_path, stop_timeout_s=stop_timeout_s)
        self.proc = self.node.popen

    def poll(self) -> int | None:
        return self.node.poll()

    def stop(self) -> str:
        self.stack.stop()  # TERM, then the whole group
        return self.log_path.read_text()

    def log(self) -> str:
        return self.node.log()


def debug_node(
    log_path: Path, policy: Path, mode: str | None, *params: str, flags: Sequence[str] = ()
) -> NodeProc:
    """The debug node (`build_debug_node`) as the node-level DDS tests start it: from the
    repository root, its log at `log_path`, RUST_LOG set and nothing else added to the
    environment; `stop` sends SIGTERM and ends its tree after 5 s."""
    return NodeProc(
        policy,
        mode,
        *params,
        flags=flags,
        binary=DEBUG_TARGET / "policy_node",
        log_path=log_path,
        cwd=ROOT,
        env=stack.child_env(ros_distro=False, rust_log="force"),
        stop_timeout_s=5.0,
    )


class Observer:
    """Reads the node's and the bridge's topics; writes /cmd_vel and /policy/operator only."""

    def __init__(self) -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic
        from sim_bridge import dds, msgs

        dds.configure_cyclone()
        self.msgs = msgs
        self.dp = dp = dds.make_participant(dds.domain_id_from_env())

        def rd(name: str, typ: type, reliable: bool) -> Any:
            q = dds.reliable_qos(100_000) if reliable else dds.sensor_qos(depth=100_000)
            return dds.Reader(dp, Topic(dp, dds.dds_topic_name(name), typ), q)

        self.js = rd("/joint_states", msgs.JointState, False)
        self.imu = rd("/imu/data", msgs.Imu, False)
        self.gt = rd("/sim/ground_truth", msgs.Odometry, False)
        self.cmds = rd("/joint_commands", msgs.JointState, True)
        self.obs = rd("/policy/observation", msgs.Float32MultiArray, True)
        self.act = rd("/policy/action", msgs.Float32MultiArray, True)
        self.state = rd("/policy/state", msgs.String, True)
        self.cmd_vel = DataWriter(
            dp, Topic(dp, dds.dds_topic_name("/cmd_vel"), msgs.Twist), qos=dds.reliable_qos()
        )
        self.operator = DataWriter(
            dp,
            Topic(dp, dds.dds_topic_name("/policy/operator"), msgs.String),
            qos=dds.reliable_qos(10),
        )
        self.got: dict[str, list[Any]] = {
            k: [] for k in ("js", "imu", "gt", "cmds", "obs", "act", "state")
        }

    def twist(self, vx: float, vy: float, wz: float) -> None:
        m = self.msgs
        self.cmd_vel.write(
            m.Twist(linear=m.Vector3(x=vx, y=vy, z=0.0), angular=m.Vector3(x=0.0, y=0.0, z=wz))
        )

    def send_operator(self, req: str) -> None:
        self.operator.write(self.msgs.String(data=req))

    def poll(self, timeout_s: float = 0.0) -> None:
        first = True
        for k in ("js", "imu", "gt", "cmds", "obs", "act", "state"):
            r = getattr(self, k)
            while True:
                batch = r.take(timeout_s if first else 0.0, max_samples=1024)
                first = False
                if not batch:
                    break
                if k == "state":
                    batch = [json.loads(s.data) for s in batch]
                self.got[k].extend(batch)

    def drain(self, idle_s: float = 1.0, max_s: float = 10.0) -> None:
        """Poll until nothing new arrived for idle_s."""
        end = time.monotonic() + max_s
        last_n, last_t = -1, time.monotonic()
        while time.monotonic() < end:
            self.poll(0.05)
            n = sum(len(v) for v in self.got.values())
            if n != last_n:
                last_n, last_t = n, time.monotonic()
            elif time.monotonic() - last_t >= idle_s:
                return

    def modes(self) -> list[str]:
        out: list[str] = []
        for s in self.got["state"]:
            if not out or out[-1] != s["mode"]:
                out.append(s["mode"])
        return out

    def transitions(self) -> list[dict[str, Any]]:
        seen, out = set(), []
        for s in self.got["state"]:
            t = s.get("last_transition")
            if t and (t["from"], t["to"], t["at"]) not in seen:
                seen.add((t["from"], t["to"], t["at"]))
                out.append(t)
        return out

    def wait_mode(self, mode: str, timeout_s: float, tick: Any = None) -> float:
        """Poll until /policy/state reports `mode`; returns the wall time it was seen."""
        end = time.monotonic() + timeout_s
        start = len(self.got["state"])
        while time.monotonic() < end:
            if tick is not None:
                tick()
            self.poll(0.02)
            if any(s["mode"] == mode for s in self.got["state"][start:]):
                return time.monotonic()
        raise AssertionError(
            f"no {mode} within {timeout_s} s; transitions {self.transitions()[-6:]}"
        )

    def by_stamp(self, key: str) -> dict[int, Any]:
        ns = self.msgs.ns_from_time
        return {ns(m.header.stamp): m for m in self.got[key]}
