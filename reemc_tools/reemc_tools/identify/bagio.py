"""A rosbag2 → `Recording` (the I/O side of recording.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from sim_bridge import msgs

from reemc_tools.bag import bag_topics, read_bag
from reemc_tools.identify.recording import (
    CommandSeries,
    FootLoad,
    IdentifyError,
    ImuSeries,
    JointSeries,
    Recording,
    StateSample,
    reference_times,
)

IMU_TOPICS = ("/imu/data", "/base_imu")


def load(path: Path, joint_names: tuple[str, ...], imu_topic: str | None = None) -> Recording:
    if not path.exists():
        raise IdentifyError(f"{path}: no such bag")
    try:
        topics = bag_topics(path)
    except Exception as e:  # rosbags' errors for a folder that is no bag
        raise IdentifyError(f"{path}: not a readable rosbag2 ({e})") from None
    imu_t = imu_topic or next((t for t in IMU_TOPICS if t in topics), None)
    need = {"/joint_states": "joint samples", "/joint_commands": "the commanded targets"}
    missing = [f"{t} ({why})" for t, why in need.items() if t not in topics]
    if imu_t is None or imu_t not in topics:
        missing.append(f"{imu_topic or ' or '.join(IMU_TOPICS)} (the IMU)")
    if "/policy/state" not in topics:
        missing.append("/policy/state (the node's mode and excitation)")
    if missing:
        raise IdentifyError(f"{path}: the bag has no " + ", no ".join(missing))
    index = {n: i for i, n in enumerate(joint_names)}
    js_t, js_log, js_q, js_qd = [], [], [], []
    im_t, im_q, im_g, im_a = [], [], [], []
    frame = ""
    c_t, c_log, c_u = [], [], []
    states: list[StateSample] = []
    f_t: dict[str, list[float]] = {"/left_ankle_ft": [], "/right_ankle_ft": []}
    f_z: dict[str, list[float]] = {"/left_ankle_ft": [], "/right_ankle_ft": []}
    variant: dict[str, Any] | None = None
    wanted = ["/joint_states", "/joint_commands", imu_t, "/policy/state", "/sim/variant", *f_t]
    for m in read_bag(path, [t for t in wanted if t in topics]):
        msg = m.decode()
        lt = m.t_ns / 1e9
        if m.topic == "/joint_states":
            q, qd = _by_name(msg, index, "/joint_states", lt)
            js_t.append(msgs.ns_from_time(msg.header.stamp) / 1e9)
            js_log.append(lt)
            js_q.append(q)
            js_qd.append(qd)
        elif m.topic == "/joint_commands":
            u, _ = _by_name(msg, index, "/joint_commands", lt, velocity=False)
            c_t.append(msgs.ns_from_time(msg.header.stamp) / 1e9)
            c_log.append(lt)
            c_u.append(u)
        elif m.topic == imu_t:
            o, g, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
            im_t.append(msgs.ns_from_time(msg.header.stamp) / 1e9)
            im_q.append((o.w, o.x, o.y, o.z))
            im_g.append((g.x, g.y, g.z))
            im_a.append((a.x, a.y, a.z))
            frame = msg.header.frame_id
        elif m.topic == "/policy/state":
            try:
                d = json.loads(msg.data)
            except ValueError:
                continue
            tr = d.get("last_transition") or {}
            reason = (tr.get("reason") or {}).get("kind") if d.get("mode") == "DAMPING" else None
            states.append(StateSample(lt, str(d.get("mode")), d.get("excitation"), reason))
        elif m.topic == "/sim/variant":
            try:
                variant = json.loads(msg.data)
            except ValueError:
                variant = None
        else:
            f_t[m.topic].append(msgs.ns_from_time(msg.header.stamp) / 1e9)
            f_z[m.topic].append(float(msg.wrench.force.z))
    for label, n in (
        ("/joint_states", len(js_t)),
        ("/joint_commands", len(c_t)),
        (imu_t, len(im_t)),
    ):
        if n == 0:
            raise IdentifyError(f"{path}: {label} has no messages")
    js = JointSeries(np.array(js_t), np.array(js_q), np.array(js_qd), np.array(js_log))
    order = np.argsort(js.t, kind="stable")
    js = JointSeries(js.t[order], js.q[order], js.qd[order], js.log_t[order])
    ct = reference_times(np.array(c_t), np.array(c_log), js.t, js.log_t)
    corder = np.argsort(ct, kind="stable")
    feet = None
    lft, rft = f_t["/left_ankle_ft"], f_t["/right_ankle_ft"]
    if lft and rft:
        n = min(len(lft), len(rft))
        feet = FootLoad(
            np.array(lft[:n]),
            np.array(f_z["/left_ankle_ft"][:n]),
            np.array(f_z["/right_ankle_ft"][:n]),
        )
    return Recording(
        source=str(path),
        joint_names=joint_names,
        joints=js,
        imu=ImuSeries(np.array(im_t), np.array(im_q), np.array(im_g), np.array(im_a), frame),
        commands=CommandSeries(ct[corder], np.array(c_u)[corder]),
        states=tuple(states),
        feet=feet,
        sim_variant=variant,
    )


def _by_name(
    msg: Any, index: dict[str, int], topic: str, lt: float, velocity: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    names = list(msg.name)
    missing = [n for n in index if n not in names]
    if missing:
        raise IdentifyError(f"{topic} at log time {lt:.3f} s lacks joints {missing}")
    pos = np.full(len(index), np.nan)
    vel = np.full(len(index), np.nan)
    for k, n in enumerate(names):
        if n in index:
            pos[index[n]] = msg.position[k] if k < len(msg.position) else np.nan
            if velocity:
                vel[index[n]] = msg.velocity[k] if k < len(msg.velocity) else np.nan
    if not velocity:
        vel[:] = 0.0
    return pos, vel
