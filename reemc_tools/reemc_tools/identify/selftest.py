"""`identify --sim --variant FILE --out DIR`: the identification's self-test over DDS.

The bridge (`sim_bridge`, lockstep) plays the variant; the node (`policy_node`, lockstep,
`excitation_enabled`, `auto_walk` off, the MJCF given so its IMU check runs) answers each tick;
this process records the bag (`reemc_tools.bag.Recorder`, the recorder the demo and the tests
use) and relays the node's answers to the bridge as the demo does (the node writes
`RELAY_TOPIC`, each answer is forwarded after this tick's operator requests, so a request lands
on the tick the session says and two runs with one seed are the same). Three sessions:

* `harness`: hanging in the bridge's harness (`--harness`), `excite` once STANDING has settled:
  latency and servo gains;
* `stand`, `stand_turned`: standing still on the floor, the second turned 180 deg
  (`--init-yaw-deg`): the IMU mount (and a floor slope, were there one).

Then the offline identification (`pipeline.identify`) runs on the bags, and `selftest.json`
compares what it found with the variant. Every DDS participant runs in this process's network
namespace: the CLI re-runs itself inside `unshare -n` with loopback up (netns.py) before any
of this starts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from reemc_tools import netns, stack
from reemc_tools.identify.recording import IdentifyError

RELAY_TOPIC = "/identify/joint_commands"
ESTOP_TOPIC = "/policy/estop"
RECORD = (
    "/joint_states",
    "/imu/data",
    "/joint_commands",
    "/policy/state",
    "/left_ankle_ft",
    "/right_ankle_ft",
    "/sim/variant",
    "/sim/ground_truth",
)
#: the harness: feet this far above the floor (m)
HARNESS_CLEARANCE_M = 0.05
#: tolerances of the self-test (issue 24)
TOL = {"latency_ms": 5.0, "kp_rel": 0.10, "kd_rel": 0.10, "imu_deg": 0.3}
#: below this base height the robot fell (m)
FALL_HEIGHT_M = 0.7
#: STANDING must have settled (snap or ramp, settle, the IMU check's window) before `excite`
EXCITE_AT_S = 1.5


@dataclass(frozen=True)
class Action:
    """At sim time `t` (s): an operator request (`excite`, `walk`, `stop`, `reset`) or the
    e-stop (`estop`, `release`)."""

    t: float
    what: str


@dataclass(frozen=True)
class Session:
    name: str
    duration_s: float
    harness_m: float | None = None
    yaw_deg: float = 0.0
    actions: tuple[Action, ...] = ()
    #: more node parameters (`name=value`)
    node_params: tuple[str, ...] = ()
    #: more bridge options
    bridge_args: tuple[str, ...] = ()
    #: /cmd_vel (vx, vy, yaw rate) from the first `walk` on
    walk_command: tuple[float, float, float] | None = None


@dataclass
class SessionRun:
    session: Session
    bag: Path
    states: list[dict[str, Any]] = field(default_factory=list)
    #: (sim time, base height) from /sim/ground_truth
    heights: list[tuple[float, float]] = field(default_factory=list)
    ticks: int = 0
    wall_s: float = 0.0
    node_log: Path | None = None
    bridge_log: Path | None = None

    def modes(self) -> list[str]:
        out: list[str] = []
        for s in self.states:
            if not out or out[-1] != s.get("mode"):
                out.append(str(s.get("mode")))
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "bag": str(self.bag),
            "states": self.states,
            "heights": self.heights,
            "ticks": self.ticks,
            "wall_s": self.wall_s,
            "node_log": str(self.node_log),
            "bridge_log": str(self.bridge_log),
        }

    @staticmethod
    def from_json(session: Session, d: dict[str, Any]) -> SessionRun:
        return SessionRun(
            session,
            Path(d["bag"]),
            d["states"],
            [tuple(h) for h in d["heights"]],  # type: ignore[misc]
            d["ticks"],
            d["wall_s"],
            Path(d["node_log"]),
            Path(d["bridge_log"]),
        )

    def fell(self) -> bool:
        return any(h < FALL_HEIGHT_M for _, h in self.heights) or any(
            ((s.get("last_transition") or {}).get("reason") or {}).get("kind")
            in ("fall", "base_too_low")
            for s in self.states
        )


def harness_session(excite_s: float) -> Session:
    return Session(
        "harness",
        EXCITE_AT_S + excite_s + 1.5,
        harness_m=HARNESS_CLEARANCE_M,
        actions=(Action(EXCITE_AT_S, "excite"),),
        node_params=(f"excitation_duration_s={excite_s}",),
    )


def stand_session(name: str, yaw_deg: float, duration_s: float = 9.0) -> Session:
    return Session(name, duration_s, yaw_deg=yaw_deg)


def run_session(
    s: Session,
    out: Path,
    policy: Path,
    variant: Path | None,
    seed: int = 0,
    node_params: Sequence[str] = (),
) -> SessionRun:
    """Play one session over DDS (bridge + node + recorder + relay, in this namespace); the
    bag goes to `out/<name>/bag`."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    from reemc_tools.bag import BagWriter, Recorder, use_recorder_cyclone_config
    from reemc_tools.topics import KNOWN_TOPICS, load_contract

    if not netns.in_private_netns():
        raise IdentifyError("--sim must run inside a private network namespace (unshare -n)")
    d = out / s.name
    d.mkdir(parents=True)
    run = SessionRun(s, d / "bag", node_log=d / "policy_node.log", bridge_log=d / "sim_bridge.log")
    dt_ns = round(load_contract(policy)["control_period_s"] * 1e9)
    ticks = round(s.duration_s * 1e9 / dt_ns)
    procs = stack.Stack(stack.child_env())  # before the recorder's DDS configuration
    node_cmd = stack.node_argv(
        policy,
        "lockstep",
        [
            f"joint_commands_topic={RELAY_TOPIC}",
            "excitation_enabled=true",
            "auto_walk=false",
            f"estop_topic={ESTOP_TOPIC}",
            "base_height_topic=/sim/ground_truth",
            *node_params,
            *s.node_params,
        ],
    )
    bridge_cmd = stack.bridge_argv(
        "--lockstep",
        "--seed",
        str(seed),
        "--policy",
        str(policy),
        "--ticks",
        str(ticks),
        "--lockstep-timeout",
        "5",
        "--wait-for-peer",
        "30",
        "--stats-json",
        str(d / "bridge_stats.json"),
        "--init-yaw-deg",
        str(s.yaw_deg),
    )
    if variant is not None:
        bridge_cmd += ["--variant", str(variant)]
    if s.harness_m is not None:
        bridge_cmd += ["--harness", str(s.harness_m)]
    bridge_cmd += list(s.bridge_args)

    old_uri = os.environ.get("CYCLONEDDS_URI")
    use_recorder_cyclone_config(d)
    dds.configure_cyclone()
    dp = dds.make_participant(dds.domain_id_from_env())
    if old_uri is None:
        os.environ.pop("CYCLONEDDS_URI", None)
    else:
        os.environ["CYCLONEDDS_URI"] = old_uri
    lock = threading.Lock()

    def on_message(topic: str, m: Any, _t: int) -> None:
        with lock:
            if topic == "/policy/state":
                with contextlib.suppress(ValueError):
                    run.states.append(json.loads(m.data))
            elif topic == "/sim/ground_truth":
                t = msgs.ns_from_time(m.header.stamp) / 1e9
                run.heights.append((t, float(m.pose.pose.position.z)))

    bag = BagWriter(run.bag)
    rec = Recorder(dp, bag, [KNOWN_TOPICS[t] for t in RECORD], on_message=on_message)

    def writer(name: str, typ: type, qos: Any) -> Any:
        return DataWriter(dp, Topic(dp, dds.dds_topic_name(name), typ), qos=qos)

    op_w = writer("/policy/operator", msgs.String, dds.reliable_qos(10))
    estop_w = writer(ESTOP_TOPIC, msgs.Bool, dds.reliable_qos(10))
    cmd_w = writer("/cmd_vel", msgs.Twist, dds.reliable_qos())
    raw = dds.Reader(
        dp, Topic(dp, dds.dds_topic_name(RELAY_TOPIC), msgs.JointState), dds.reliable_qos(1000)
    )
    stop_kw: dict[str, Any] = {"stop_signal": signal.SIGINT, "stop_timeout_s": 5.0}
    t_wall = time.monotonic()
    bridge = procs.bridge(bridge_cmd, run.bridge_log, **stop_kw)
    try:
        if not rec.wait_matched(["/joint_states"], 60.0):
            raise IdentifyError(f"{s.name}: the bridge published nothing in 60 s ({d})")
        node = procs.node(node_cmd, run.node_log, **stop_kw)
        end = time.monotonic() + 60.0
        while raw.matched_writers() == 0:
            if node.poll() is not None:
                raise IdentifyError(f"{s.name}: policy_node exited {node.returncode}; see {d}")
            if time.monotonic() > end:
                raise IdentifyError(f"{s.name}: policy_node did not start in 60 s; see {d}")
            time.sleep(0.02)
        # only now a /joint_commands writer exists: the bridge starts tick 0
        relay_w = writer("/joint_commands", msgs.JointState, dds.reliable_qos())
        while relay_w.get_publication_matched_status().current_count == 0:
            if time.monotonic() > end:
                raise IdentifyError(f"{s.name}: the bridge never matched the relay")
            time.sleep(0.005)
        pending = sorted(s.actions, key=lambda a: a.t)
        walking = False
        last_seen = time.monotonic()
        while bridge.poll() is None:
            if node.poll() is not None:
                raise IdentifyError(f"{s.name}: policy_node exited {node.returncode}; see {d}")
            got = raw.take(0.005, 64)
            if not got:
                if time.monotonic() - last_seen > 30.0:
                    raise IdentifyError(f"{s.name}: no answer from the node for 30 s; see {d}")
                continue
            last_seen = time.monotonic()
            for c in got:
                t_next = (msgs.ns_from_time(c.header.stamp) + dt_ns) / 1e9
                while pending and pending[0].t <= t_next + 1e-9:
                    a = pending.pop(0)
                    if a.what in ("estop", "release"):
                        estop_w.write(msgs.Bool(data=a.what == "estop"))
                    else:
                        op_w.write(msgs.String(data=a.what))
                        walking |= a.what == "walk"
                if walking and s.walk_command is not None:
                    vx, vy, wz = s.walk_command
                    cmd_w.write(
                        msgs.Twist(
                            linear=msgs.Vector3(x=vx, y=vy, z=0.0),
                            angular=msgs.Vector3(x=0.0, y=0.0, z=wz),
                        )
                    )
                run.ticks += 1
                if t_next * 1e9 >= (ticks - 0.5) * dt_ns:
                    # the last tick: let the recorder catch up before the bridge steps once
                    # more and exits, taking its writers with it
                    rec.wait_idle(idle_s=0.05, max_s=3.0)
                relay_w.write(c)
        brc = bridge.wait(timeout=30)
        if brc != 0:
            raise IdentifyError(f"{s.name}: sim_bridge exited {brc}; see {run.bridge_log}")
    finally:
        procs.stop()  # the node (if it started), then the bridge
        rec.wait_idle(idle_s=0.3, max_s=5.0)
        rec.close()
    run.wall_s = time.monotonic() - t_wall
    return run


def session_to_json(s: Session) -> str:
    d = dataclasses.asdict(s)
    return json.dumps(d)


def session_from_json(text: str) -> Session:
    d = json.loads(text)
    d["actions"] = tuple(Action(**a) for a in d["actions"])
    d["node_params"] = tuple(d["node_params"])
    d["bridge_args"] = tuple(d["bridge_args"])
    if d["walk_command"] is not None:
        d["walk_command"] = tuple(d["walk_command"])
    return Session(**d)


def play(
    s: Session,
    out: Path,
    policy: Path,
    variant: Path | None,
    seed: int = 0,
    node_params: Sequence[str] = (),
    timeout_s: float = 600.0,
) -> SessionRun:
    """[`run_session`] in a process of its own (in this network namespace): each session gets
    fresh DDS participants, and a crash cannot take the caller with it."""
    cmd = [
        sys.executable,
        "-m",
        "reemc_tools.identify.selftest",
        "--session",
        session_to_json(s),
        "--out",
        str(out),
        "--policy",
        str(policy),
        "--seed",
        str(seed),
    ]
    if variant is not None:
        cmd += ["--variant", str(variant)]
    for p in node_params:
        cmd += ["--node-param", p]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    result = out / s.name / "session.json"
    if r.returncode != 0 or not result.exists():
        tail = (r.stdout + r.stderr)[-3000:]
        raise IdentifyError(f"session {s.name} failed (exit {r.returncode}):\n{tail}")
    return SessionRun.from_json(s, json.loads(result.read_text()))


def _session_main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="one self-test session (identify --sim's child)")
    p.add_argument("--session", required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--variant", type=Path, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--node-param", action="append", default=[])
    a = p.parse_args(argv)
    s = session_from_json(a.session)
    try:
        r = run_session(s, a.out, a.policy, a.variant, a.seed, a.node_param)
    except IdentifyError as e:
        print(f"identify --sim: {e}", file=sys.stderr)
        return 2
    (a.out / s.name / "session.json").write_text(json.dumps(r.to_json()))
    return 0


def truth(variant: Path, control_period_s: float, timestep_s: float) -> dict[str, Any]:
    """The variant's values as the bridge plays them (latency on the physics step grid)."""
    from sim_bridge.variant import Variant

    v = Variant.load(variant)
    return {
        "name": v.name,
        "latency_s": v.latency_substeps(timestep_s, control_period_s) * timestep_s,
        "kp_scale": v.kp_scale,
        "kd_scale": v.kd_scale,
        "imu_rpy_deg": list(v.imu_rpy_deg),
        "payload_kg": v.payload_kg,
        "friction": v.friction,
        "noise_scale": v.noise_scale,
    }


def compare(ident: dict[str, Any], want: dict[str, Any]) -> dict[str, Any]:
    """Errors of the identification against the variant, and whether each is in tolerance."""
    err: dict[str, Any] = {}
    ok: dict[str, bool] = {}
    if ident.get("latency_s") is not None:
        err["latency_ms"] = 1000.0 * (ident["latency_s"] - want["latency_s"])
        ok["latency"] = abs(err["latency_ms"]) <= TOL["latency_ms"]
        for k in ("kp", "kd"):
            err[f"{k}_rel"] = ident[f"{k}_scale"] / want[f"{k}_scale"] - 1.0
            ok[k] = abs(err[f"{k}_rel"]) <= TOL[f"{k}_rel"]
    if ident.get("imu_rpy_deg") is not None:
        for i, k in enumerate(("roll", "pitch")):
            err[f"{k}_deg"] = ident["imu_rpy_deg"][i] - want["imu_rpy_deg"][i]
            ok[k] = abs(err[f"{k}_deg"]) <= TOL["imu_deg"]
    return {"error": err, "within": ok, "pass": bool(ok) and all(ok.values())}


def selftest(
    variant: Path,
    out: Path,
    policy: Path,
    seed: int = 0,
    excite_s: float = 12.0,
    per_joint: bool = True,
    stand: bool = True,
) -> dict[str, Any]:
    """The three sessions, then the identification; writes into `out` (created) and returns
    selftest.json's content."""
    import mujoco
    from sim_bridge.model import MODEL_PATH
    from sim_bridge.sim import resolve_control_period

    from reemc_tools.identify import bagio, pipeline, report

    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    names = tuple(
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[i, 0]))
        for i in range(model.nu)
    )
    period, _ = resolve_control_period(model, None)
    want = truth(variant, period, float(model.opt.timestep))
    sessions = [harness_session(excite_s)]
    if stand:
        sessions += [stand_session("stand", 0.0), stand_session("stand_turned", 180.0)]
    bags = out / "bags"
    runs = []
    notes = []
    t0 = time.monotonic()
    for i, s in enumerate(sessions):
        # a seed per session: a real robot's sensor noise is not the same sample by sample in
        # two recordings (with one seed the two stands' IMU noise added up instead of averaging)
        r = play(s, bags, policy, variant, seed + i)
        print(
            f"identify --sim: {s.name}: {r.ticks} ticks in {r.wall_s:.1f} s, modes "
            f"{' -> '.join(r.modes())}",
            flush=True,
        )
        if s.harness_m is None and r.fell():
            notes.append(f"{s.name}: the variant cannot stand still on the default pose (fell)")
            continue
        runs.append(r)
    recs = [bagio.load(r.bag, names) for r in runs]
    res = pipeline.identify(recs, None, (0.0, 0.0, 0.0), per_joint=per_joint)
    plots = []
    if res.servo is not None and res.replay is not None:
        from reemc_tools.identify.replay import ServoParams

        report.plot_fit(res.replay, ServoParams(), res.servo.params, out / "joints_fit.png")
        plots.append("joints_fit.png")
    report.write(out, res.ident, period, plots)
    summary = {
        "variant": want,
        "identified": {
            k: res.ident.get(k) for k in ("latency_s", "kp_scale", "kd_scale", "imu_rpy_deg")
        },
        **compare(res.ident, want),
        "tolerance": TOL,
        "sessions": [
            {"name": r.session.name, "ticks": r.ticks, "wall_s": r.wall_s, "modes": r.modes()}
            for r in runs
        ],
        "notes": notes,
        "wall_s": time.monotonic() - t0,
    }
    (out / "selftest.json").write_text(json.dumps(summary, indent=1))
    return summary


def fmt_row(s: dict[str, Any]) -> str:
    """One row of the README's table."""
    v, e = s["variant"], s["error"]
    imu = (
        f"{v['imu_rpy_deg'][0]:g}, {v['imu_rpy_deg'][1]:g} "
        f"({e['roll_deg']:+.2f}, {e['pitch_deg']:+.2f})"
        if "roll_deg" in e
        else f"{v['imu_rpy_deg'][0]:g}, {v['imu_rpy_deg'][1]:g} (not measured)"
    )
    fr = v["friction"] if v["friction"] is not None else "MJCF"
    return (
        f"| {v['name']} | {v['latency_s'] * 1000:g} ({e.get('latency_ms', math.nan):+.1f}) | "
        f"{v['kp_scale']:g} ({100 * e.get('kp_rel', math.nan):+.1f} %) | "
        f"{v['kd_scale']:g} ({100 * e.get('kd_rel', math.nan):+.1f} %) | {imu} | "
        f"{v['payload_kg']:g} kg, {fr}, {v['noise_scale']:g}x | "
        f"{'yes' if s['pass'] else 'NO'} | {s['wall_s']:.0f} s |"
    )


if __name__ == "__main__":
    sys.exit(_session_main())
