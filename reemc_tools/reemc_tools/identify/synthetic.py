"""Synthetic recordings for the identification's offline tests and sweep: the bridge's `Sim`
(no DDS, no node) plays a variant, the excitation's shape moves the legs about the default pose
(`multisine`, the oracle of policy_node/src/core/excitation.rs), and the samples are kept as a bag
holds them (`write_bag`). The DDS self-test (`identify --sim`) is the real thing."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from sim_bridge.sim import Sim, SimConfig
from sim_bridge.variant import Variant

from reemc_tools.identify.recording import (
    CommandSeries,
    FootLoad,
    ImuSeries,
    JointSeries,
    Recording,
    StateSample,
)


def multisine(t: np.ndarray, joint: int, duration_s: float, amp: float = 0.03) -> np.ndarray:
    """The excitation's shape (policy_node/src/core/excitation.rs is the one the node plays; this is
    the tests' oracle of it): joint type n = j mod 6 (both legs alike) sums 4 sines at
    0.5 + 0.125 (n + 6 i) Hz, i = 0..3, phases pi i^2 / 4 + n, amplitude amp / 4 each, under
    a raised-cosine taper of 1 s at both ends."""
    n = joint % 6
    s = np.zeros_like(t)
    for i in range(4):
        f = 0.5 + 0.125 * (n + 6 * i)
        s = s + amp / 4 * np.sin(2 * np.pi * f * t + np.pi * i * i / 4 + n)
    ramp = np.clip(np.minimum(t, duration_s - t) / 1.0, 0.0, 1.0)
    return s * 0.5 * (1 - np.cos(np.pi * ramp))


def record(
    variant: Variant,
    harness: bool = True,
    rest_s: float = 1.0,
    excite_s: float = 8.0,
    after_s: float = 0.5,
    seed: int = 0,
    base_yaw: float = 0.0,
) -> Recording:
    sim = Sim(SimConfig(variant=variant, harness_clearance_m=0.05 if harness else None))
    sim.reset(seed=seed, base_yaw=base_yaw)
    period = sim.control_period_s
    n_rest, n_ex, n_after = (round(x / period) for x in (rest_s, excite_s, after_s))
    ts, qs, qds, quats, gyros, accs, fl, fr = [], [], [], [], [], [], [], []
    ct, cu = [], []
    states: list[StateSample] = []
    nj = len(sim.joint_names)
    for k in range(n_rest + n_ex + n_after):
        snap = sim.read_sensors()
        t = snap.time_s
        ts.append(t)
        qs.append(snap.joints.position)
        qds.append(snap.joints.velocity)
        quats.append(snap.imu.orientation_wxyz)
        gyros.append(snap.imu.angular_velocity)
        accs.append(snap.imu.linear_acceleration)
        fl.append(snap.left_foot.force[2])
        fr.append(snap.right_foot.force[2])
        target = sim.default_pose.copy()
        active = n_rest <= k < n_rest + n_ex
        if active:
            te = (k - n_rest) * period
            for j in range(nj):
                target[j] += multisine(np.array([te]), j, excite_s)[0]
        ex = {"state": "running" if active else ("done" if k >= n_rest + n_ex else "idle")}
        states.append(StateSample(log_t=t + 1e-4, mode="STANDING", excitation=ex))
        sim.set_targets_by_name(sim.joint_names, target)
        ct.append(t)
        cu.append(target)
        sim.step_control_period()
    t_arr = np.array(ts)
    return Recording(
        source=f"synthetic {variant.name}",
        joint_names=sim.joint_names,
        joints=JointSeries(t_arr, np.array(qs), np.array(qds), t_arr + 1e-5),
        imu=ImuSeries(t_arr, np.array(quats), np.array(gyros), np.array(accs), "base_link"),
        commands=CommandSeries(np.array(ct), np.array(cu)),
        states=tuple(states),
        feet=FootLoad(t_arr, np.array(fl), np.array(fr)),
        sim_variant=json.loads(variant.to_json()),
    )


def deg(x: float) -> float:
    return math.degrees(x)


def as_dict(r: Recording) -> dict[str, Any]:
    return {"n": len(r.joints.t)}


def write_bag(rec: Recording, path: Any, drop: tuple[str, ...] = ()) -> None:
    """`rec` as a rosbag2 the way the recorder writes one (log time = stamp + a little)."""
    from sim_bridge import msgs

    from reemc_tools.bag import BagWriter
    from reemc_tools.topics import KNOWN_TOPICS

    topics = [
        "/joint_states",
        "/imu/data",
        "/joint_commands",
        "/policy/state",
        "/left_ankle_ft",
        "/right_ankle_ft",
        "/sim/variant",
    ]
    events: list[tuple[int, str, Any]] = []
    names = list(rec.joint_names)
    ns = lambda t: round(t * 1e9)  # noqa: E731
    for i, t in enumerate(rec.joints.t):
        h = msgs.Header(stamp=msgs.time_from_ns(ns(t)), frame_id="")
        events.append(
            (
                ns(t) + 10_000,
                "/joint_states",
                msgs.JointState(
                    header=h,
                    name=names,
                    position=rec.joints.q[i].tolist(),
                    velocity=rec.joints.qd[i].tolist(),
                    effort=[0.0] * len(names),
                ),
            )
        )
        hi = msgs.Header(stamp=msgs.time_from_ns(ns(t)), frame_id=rec.imu.frame_id)
        events.append(
            (
                ns(t) + 20_000,
                "/imu/data",
                msgs.Imu(
                    header=hi,
                    orientation=msgs.quat_from_wxyz(rec.imu.quat_wxyz[i]),
                    orientation_covariance=[0.0] * 9,
                    angular_velocity=msgs.vec3(rec.imu.gyro[i]),
                    angular_velocity_covariance=[0.0] * 9,
                    linear_acceleration=msgs.vec3(rec.imu.acc[i]),
                    linear_acceleration_covariance=[0.0] * 9,
                ),
            )
        )
        if rec.feet is not None:
            for side, fz in (("left", rec.feet.fz_left[i]), ("right", rec.feet.fz_right[i])):
                events.append(
                    (
                        ns(t) + 30_000,
                        f"/{side}_ankle_ft",
                        msgs.WrenchStamped(
                            header=msgs.Header(
                                stamp=msgs.time_from_ns(ns(t)), frame_id=f"{side}_sole_link"
                            ),
                            wrench=msgs.Wrench(
                                force=msgs.vec3((0.0, 0.0, fz)), torque=msgs.vec3((0.0, 0.0, 0.0))
                            ),
                        ),
                    )
                )
    for i, t in enumerate(rec.commands.t):
        events.append(
            (
                ns(t) + 50_000,
                "/joint_commands",
                msgs.JointState(
                    header=msgs.Header(stamp=msgs.time_from_ns(ns(t)), frame_id=""),
                    name=names,
                    position=rec.commands.targets[i].tolist(),
                    velocity=[],
                    effort=[],
                ),
            )
        )
    for s in rec.states:
        d = {"mode": s.mode, "excitation": s.excitation}
        if s.reason:
            d["last_transition"] = {"to": s.mode, "reason": {"kind": s.reason}}
        events.append((ns(s.log_t) + 60_000, "/policy/state", msgs.String(data=json.dumps(d))))
    if rec.sim_variant is not None:
        events.append((0, "/sim/variant", msgs.String(data=json.dumps(rec.sim_variant))))
    events.sort(key=lambda e: e[0])
    with BagWriter(path) as w:
        for t in topics:
            if t not in drop:
                w.add_topic(KNOWN_TOPICS[t])
        for t_ns, topic, m in events:
            if topic not in drop:
                w.write_msg(topic, t_ns, m)
