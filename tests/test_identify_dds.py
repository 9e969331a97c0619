"""Issue 24 over DDS: the node's excitation, its start-up IMU mount check, and the
identification's self-test (`launch_scripts/identify --sim`), each inside `unshare -n`.

Every scenario is a lockstep session of `reemc_tools.identify.selftest` (the bridge plays a
variant, the node answers, the session's own recorder writes the bag, operator requests land
on the tick they are given for); the outer pytest test re-runs this file with a flag inside a
private network namespace (`_sil.run_file_in_netns`).

1. the self-test finds two variants within ±5 ms, ±10 %, ±0.3 deg;
2. the excitation plays: targets within the contract's limits and the URDF's velocity limits,
   about the default by at most 0.03 rad, the robot standing (nominal and at a corner of the
   box); a walk sent mid-excitation waits for its end;
3. an e-stop mid-excitation damps it (DAMPING, excitation aborted); so do stale sensors (real
   time: the bridge killed mid-excitation);
4. the IMU mount 3 deg off, the node configured nominal: it warns and refuses `walk`; configured
   right: it walks.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import _sil

POLICY = _sil.TRAINED_POLICY
VEL_LIMITS = _sil.ROOT / "policy_node" / "profiles" / "reemc_velocity_limits.yaml"

#: the self-test's variants: inside the box, and a little beyond it in gains and IMU
VARIANT_A = {
    "name": "ci-a",
    "latency_periods": 1.0,
    "kp_scale": 1.2,
    "kd_scale": 0.8,
    "imu_rpy_deg": [2.0, -1.5, 0.0],
    "payload_kg": 5.0,
    "noise_scale": 1.0,
}
VARIANT_B = {
    "name": "ci-b",
    "latency_periods": 2.5,
    "kp_scale": 0.9,
    "kd_scale": 1.4,
    "imu_rpy_deg": [-3.5, 3.0, 0.0],
    "friction": 0.5,
    "payload_kg": 12.0,
    "noise_scale": 1.0,
}
#: a corner of the box for the excitation's "does not fall"
CORNER = {
    "name": "corner",
    "latency_periods": 2.0,
    "kp_scale": 1.5,
    "kd_scale": 0.6,
    "payload_kg": 15.0,
    "friction": 0.3,
    "noise_scale": 2.0,
}


def _variant(tmp: Path, v: dict[str, Any]) -> Path:
    p = tmp / f"{v['name']}.yaml"
    p.write_text(yaml.safe_dump(v))
    return p


# ---------------------------------------------------------------------------------------------
# outer (pytest)


def test_selftest_over_dds_finds_two_variants() -> None:
    _sil.run_file_in_netns(__file__, "--selftest", 71, timeout_s=240)


def test_excitation_over_dds_stays_within_limits_and_the_robot_stands() -> None:
    _sil.run_file_in_netns(__file__, "--excitation", 72, timeout_s=180)


def test_estop_mid_excitation_damps_it() -> None:
    _sil.run_file_in_netns(__file__, "--estop", 73, timeout_s=120)


def test_stale_sensors_mid_excitation_damp_it() -> None:
    _sil.run_file_in_netns(__file__, "--stale", 75, timeout_s=120)


def test_imu_mount_check_over_dds_refuses_a_wrong_mount_and_walks_a_right_one() -> None:
    _sil.run_file_in_netns(__file__, "--imu-check", 74, timeout_s=180)


# ---------------------------------------------------------------------------------------------
# inner (inside unshare -n)


def _contract() -> dict[str, Any]:
    return json.loads((POLICY / "policy.json").read_text())


def inner_selftest() -> None:
    from reemc_tools.identify.cli import main

    tmp = Path(tempfile.mkdtemp(prefix="identify_dds_"))
    for v in (VARIANT_A, VARIANT_B):
        out = tmp / f"out_{v['name']}"
        rc = main(
            [
                "--sim",
                "--variant",
                str(_variant(tmp, v)),
                "--out",
                str(out),
                "--policy",
                str(POLICY),
                "--excite-s",
                "8",
                "--no-per-joint",
            ]
        )
        s = json.loads((out / "selftest.json").read_text())
        print(v["name"], json.dumps(s["error"]), f"{s['wall_s']:.1f} s", flush=True)
        assert rc == 0, s
        assert s["pass"], s
        # every value was measured: both headings stood, the harness fit ran
        assert set(s["within"]) == {"latency", "kp", "kd", "roll", "pitch"}, s["within"]
        assert (out / "identification.json").exists() and (out / "report.md").exists()
    print("INNER OK")


def _excitation_window(states: list[dict[str, Any]]) -> tuple[int, int]:
    """Indices of the first and last state with the excitation running."""
    run = [i for i, s in enumerate(states) if (s.get("excitation") or {}).get("state") == "running"]
    assert run, "the excitation never ran"
    return run[0], run[-1]


def _check_excitation_bag(run: Any, excite_at: float, dur: float, walks: bool = False) -> None:
    """The bag's targets from the start until the first WALKING state (all of it when the
    session does not walk): within the contract's and the URDF's limits, about the default by
    at most 0.03 rad while the excitation runs, the default again once it is done."""
    from reemc_tools.identify import bagio

    c = _contract()
    names = tuple(j["name"] for j in c["joints"])
    lower = np.array([j["lower"] for j in c["joints"]])
    upper = np.array([j["upper"] for j in c["joints"]])
    default = np.array([j["default"] for j in c["joints"]])
    vmax = yaml.safe_load(VEL_LIMITS.read_text())["velocity_limits"]
    vlim = np.array([vmax[n] for n in names])
    rec = bagio.load(run.bag, names)
    # one answer per tick (a tick's sensors re-sent after a timeout are answered again)
    t, first = np.unique(rec.commands.t, return_index=True)
    u = rec.commands.targets[first]
    assert len(t) > 0.9 * len(rec.joints.t), (len(t), len(rec.joints.t))
    if walks:  # the policy's targets are not the excitation's: up to the walk's first tick
        k = next(i for i, s in enumerate(rec.states) if s.mode == "WALKING")
        keep = t < rec.log_to_stamp(rec.states[k].log_t) - 1e-6
        t, u = t[keep], u[keep]
    assert np.all(u >= lower - 1e-12) and np.all(u <= upper + 1e-12), "targets within limits"
    speed = np.abs(np.diff(u, axis=0)) / np.diff(t)[:, None]
    assert np.all(speed <= vlim), f"URDF velocity limits: {speed.max(axis=0)}"
    assert speed.max() <= 0.683 + 1e-6, f"the excitation's own bound: {speed.max()}"
    ex = (t >= excite_at) & (t <= excite_at + dur)
    off = np.abs(u[ex] - default)
    assert off.max() <= 0.03 + 1e-9, off.max()
    assert off.max() > 0.015, "it moved"
    # outside the excitation the targets are the default
    # once done, the default: the rest of the bag, or the last tick before the walk began
    quiet = t > excite_at + dur + 0.1 if not walks else t == t[-1]
    assert quiet.any() and np.abs(u[quiet] - default).max() < 1e-9, (t[-1], u[-1] - default)
    assert not run.fell(), f"fell: lowest base {min(h for _, h in run.heights):.3f} m"
    assert "DAMPING" not in run.modes()
    assert walks or "WALKING" not in run.modes()
    i0, i1 = _excitation_window(run.states)
    assert any((s.get("excitation") or {}).get("state") == "done" for s in run.states[i1:])


def inner_excitation() -> None:
    from reemc_tools.identify import selftest as st

    tmp = Path(tempfile.mkdtemp(prefix="identify_dds_"))
    dur = 8.0
    at = st.EXCITE_AT_S
    # nominal, on the floor, with a walk sent mid-excitation: it waits for the end
    s = st.Session(
        "floor",
        at + dur + 2.5,
        actions=(st.Action(at, "excite"), st.Action(at + 3.0, "walk")),
        node_params=(f"excitation_duration_s={dur}",),
    )
    run = st.play(s, tmp / "nominal", POLICY, None)
    modes = run.modes()
    assert modes[-1] == "WALKING", modes
    i0, i1 = _excitation_window(run.states)
    walking = [i for i, s in enumerate(run.states) if s["mode"] == "WALKING"]
    assert walking[0] > i1, "walking began only after the excitation ended"
    ended = next(s for s in run.states[i1:] if (s.get("excitation") or {}).get("state") == "done")
    assert ended["mode"] == "STANDING"
    _check_excitation_bag(run, at, dur, walks=True)
    # a corner of the box: latency 40 ms, kp 1.5, kd 0.6, +15 kg, friction 0.3, 2x noise
    corner = st.Session(
        "corner", at + dur + 1.5, actions=(st.Action(at, "excite"),), node_params=s.node_params
    )
    _check_excitation_bag(st.play(corner, tmp / "corner", POLICY, _variant(tmp, CORNER)), at, dur)
    print("INNER OK")


def inner_estop() -> None:
    from reemc_tools.identify import selftest as st

    tmp = Path(tempfile.mkdtemp(prefix="identify_dds_"))
    at = st.EXCITE_AT_S
    s = st.Session(
        "estop",
        at + 4.0,
        actions=(st.Action(at, "excite"), st.Action(at + 2.0, "estop")),
        node_params=("excitation_duration_s=8",),
    )
    run = st.play(s, tmp, POLICY, None)
    assert run.modes()[-1] == "DAMPING", run.modes()
    last = run.states[-1]
    assert last["last_transition"]["to"] == "DAMPING"
    assert last["last_transition"]["reason"]["kind"] == "emergency_stop", last["last_transition"]
    assert last["excitation"]["state"] == "aborted", last["excitation"]
    assert last["estop"] is True
    _excitation_window(run.states)  # it did run
    log = Path(run.node_log).read_text()  # type: ignore[arg-type]
    assert "excitation: aborted" in log, log[-2000:]
    print("INNER OK")


def inner_stale() -> None:
    """Real time: the bridge killed while the excitation plays → DAMPING (stale sensors) within
    the sensor timeout, the excitation aborted."""
    import time

    from reemc_tools import netns

    assert netns.in_private_netns(), "DDS only inside unshare -n"
    timeout_s = 0.3
    o = _sil.Observer()
    node = _sil.NodeProc(
        POLICY,
        "realtime",
        "stand_ramp_s=0.3",
        "stand_settle_s=0.2",
        "auto_walk=false",
        "excitation_enabled=true",
        f"sensor_timeout_s={timeout_s}",
        "state_rate_hz=50",
    )
    bridge = _sil.Bridge("--seed", "1", "--policy", str(POLICY))
    try:
        o.wait_mode("STANDING", 30.0)
        end = time.monotonic() + 60.0
        while True:  # excite until it runs (refused while STANDING has not settled)
            o.send_operator("excite")
            o.poll(0.3)
            ex = [s.get("excitation") or {} for s in o.got["state"]]
            if any(e.get("state") == "running" for e in ex):
                break
            assert time.monotonic() < end, ex[-1:]
        o.poll(1.0)
        bridge.proc.kill()
        t_kill = time.monotonic()
        t_damp = o.wait_mode("DAMPING", 10.0)
        o.drain(0.5, 5.0)
    finally:
        log = node.stop()
        bridge.proc.kill()
    last = o.got["state"][-1]
    assert last["mode"] == "DAMPING", last
    assert last["last_transition"]["reason"]["kind"] in ("stale_joints", "stale_imu"), last
    assert last["excitation"]["state"] == "aborted", last["excitation"]
    # seen from this (loaded) process; the node's own staleness bound has its own tests
    assert t_damp - t_kill <= timeout_s + 1.5, t_damp - t_kill
    assert "excitation: aborted" in log, log[-2000:]
    print("INNER OK")


def inner_imu_check() -> None:
    from reemc_tools.identify import selftest as st

    tmp = Path(tempfile.mkdtemp(prefix="identify_dds_"))
    off = _variant(tmp, {"name": "imu3", "imu_rpy_deg": [3.0, 0.0, 0.0]})
    walk = (st.Action(2.0, "walk"),)
    # configured nominal: the check fails, the walk is refused, the robot stands
    s = st.Session("nominal_config", 4.0, actions=walk)
    run = st.play(s, tmp / "a", POLICY, off)
    assert "WALKING" not in run.modes(), run.modes()
    chk = run.states[-1]["imu_mount_check"]
    assert chk["result"]["verdict"] == "fail", chk
    assert abs(chk["result"]["error_deg"] - 3.0) < 0.3, chk
    log = Path(run.node_log).read_text()  # type: ignore[arg-type]
    assert "IMU mount check FAILED" in log, log[-2000:]
    assert "Walk refused: the IMU mount check failed" in log, log[-2000:]
    assert run.states[-1]["counters"]["refused_requests"] >= 1
    # configured right (imu_mount = the variant's 3 deg roll): it walks
    rad = math.radians(3.0)
    s = st.Session(
        "right_config", 4.0, actions=walk, node_params=(f"imu_mount=[{rad!r}, 0.0, 0.0]",)
    )
    run = st.play(s, tmp / "b", POLICY, off)
    assert run.modes()[-1] == "WALKING", run.modes()
    chk = next(x["imu_mount_check"] for x in run.states if x["mode"] == "WALKING")
    assert chk["result"]["verdict"] == "pass" and chk["result"]["error_deg"] < 0.5, chk
    assert not run.fell()
    print("INNER OK")


if __name__ == "__main__":
    flags = {
        "--selftest": inner_selftest,
        "--excitation": inner_excitation,
        "--estop": inner_estop,
        "--stale": inner_stale,
        "--imu-check": inner_imu_check,
    }
    for f, fn in flags.items():
        if f in sys.argv:
            fn()
            sys.exit(0)
    sys.exit(f"expected one of {list(flags)}")
