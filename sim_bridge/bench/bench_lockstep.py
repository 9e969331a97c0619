"""Lockstep stepping throughput of sim_bridge, without DDS and with DDS in the loop.

    python sim_bridge/bench/bench_lockstep.py [--ticks 2000] [--repeats 3] [--json out.json]

Without DDS: `Sim` alone (physics; + sensor snapshot; + message building and CDR encoding).
With DDS: the bridge's lockstep loop (BridgeIO, Cyclone, loopback) against a Python responder
process that answers every /joint_states with a stamped /joint_commands, both inside a private
network namespace (`unshare -n`), plus a real-time run reporting its real-time factor and
pacing lateness. Prints a Markdown table (for BENCHMARKS.md) and optionally writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve()


def machine() -> dict[str, Any]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import mujoco

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "loadavg_at_start": os.getloadavg(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
    }


def bench_no_dds(ticks: int, repeats: int) -> dict[str, list[float]]:
    from sim_bridge.bridge import snapshot_to_messages
    from sim_bridge.sim import Sim

    out: dict[str, list[float]] = {"physics": [], "physics+sensors": [], "physics+sensors+msgs": []}
    for _ in range(repeats):
        for label in out:
            sim = Sim()
            t0 = time.perf_counter()
            for _ in range(ticks):
                sim.step_control_period()
                if label != "physics":
                    s = sim.read_sensors()
                    if label == "physics+sensors+msgs":
                        m = snapshot_to_messages(s)
                        for x in (
                            m.joint_states,
                            m.imu,
                            m.left_ft,
                            m.right_ft,
                            m.ground_truth,
                            m.clock,
                        ):
                            x.serialize()
            out[label].append(ticks / (time.perf_counter() - t0))
    return out


def inner_dds(ticks: int, repeats: int, rt_seconds: float) -> dict[str, Any]:
    """Runs inside the namespace: the bridge in this process, the responder as a subprocess."""
    from sim_bridge.bridge import Bridge, BridgeIO, BridgeOptions, Topics
    from sim_bridge.sim import Sim

    resp = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge.tool", "respond", "--duration", "600"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd="/",
    )
    try:
        io = BridgeIO(int(os.environ["ROS_DOMAIN_ID"]), Topics(), rosout=False)
        lock: list[dict[str, Any]] = []
        for _ in range(repeats):
            sim = Sim()
            b = Bridge(sim, io, BridgeOptions(lockstep=True, wait_for_peer_s=30.0))
            assert b.wait_for_peer(), "responder not discovered"
            stamps: list[float] = []
            b.hooks.append(lambda s, st=stamps: st.append(time.perf_counter()))
            st = b.run_lockstep(max_ticks=ticks)
            dt = np.diff(np.asarray(stamps)) * 1e3
            lock.append(
                {
                    "ticks_per_s": st.ticks / st.wall_time_s,
                    "tick_ms_p50": float(np.percentile(dt, 50)),
                    "tick_ms_p99": float(np.percentile(dt, 99)),
                    "tick_ms_max": float(dt.max()),
                    "timeouts": st.lockstep_timeouts,
                    "accepted": st.commands_accepted,
                }
            )
        sim = Sim()
        b = Bridge(sim, io, BridgeOptions(report_every_s=1e9))
        st = b.run_realtime(duration_s=rt_seconds)
        rt = {
            "seconds": rt_seconds,
            "real_time_factor": st.real_time_factor,
            "late_ticks": st.late_ticks,
            "pacer_ticks": round(rt_seconds / (sim.control_period_s / sim.substeps)),
            "lateness_ms_p50": st.lateness_p50_ms,
            "lateness_ms_p99": st.lateness_p99_ms,
            "lateness_ms_max": st.lateness_max_ms,
            "command_age_ms_mean": st.command_age_ms_mean,
            "commands_accepted": st.commands_accepted,
        }
        io.close()
        return {"lockstep": lock, "realtime": rt}
    finally:
        resp.terminate()
        resp.wait(timeout=10)


def bench_dds(ticks: int, repeats: int, rt_seconds: float, domain: int) -> dict[str, Any]:
    code = (
        f"import sys, json; sys.path.insert(0, {str(HERE.parent)!r}); import bench_lockstep "
        f"as b; print('RESULT' + json.dumps(b.inner_dds({ticks}, {repeats}, {rt_seconds})))"
    )
    script = (
        f"set -e; ip link set lo up; export ROS_DOMAIN_ID={domain}; unset CYCLONEDDS_URI; "
        f"exec {shlex.quote(sys.executable)} -c {shlex.quote(code)}"
    )
    r = subprocess.run(
        ["unshare", "-n", "bash", "-c", script],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
        cwd="/",
    )
    line = next((x for x in r.stdout.splitlines() if x.startswith("RESULT")), None)
    if r.returncode != 0 or line is None:
        raise SystemExit(f"DDS benchmark failed:\n{r.stdout}\n{r.stderr}")
    return json.loads(line[len("RESULT") :])


def med(xs: list[float]) -> float:
    return float(np.median(xs))


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--ticks", type=int, default=2000)
    p.add_argument("--dds-ticks", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rt-seconds", type=float, default=10.0)
    p.add_argument("--domain", type=int, default=77)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()

    info = machine()
    nodds = bench_no_dds(a.ticks, a.repeats)
    dds = bench_dds(a.dds_ticks, a.repeats, a.rt_seconds, a.domain)
    info["loadavg_at_end"] = os.getloadavg()
    result = {
        "machine": info,
        "no_dds_ticks_per_s": nodds,
        "dds": dds,
        "args": vars(a) | {"json": str(a.json) if a.json else None},
    }
    if a.json:
        a.json.write_text(json.dumps(result, indent=2) + "\n")

    period = 0.02
    print(
        f"Machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, "
        f"MuJoCo {info['mujoco']}; load average at start "
        f"{', '.join(f'{x:.2f}' for x in info['loadavg_at_start'])}."
    )
    print()
    print(
        f"| lockstep, 20 ms control tick | ticks/s (median of {a.repeats}; range) | x real time |"
    )
    print("|---|---|---|")
    for label, xs in nodds.items():
        print(
            f"| no DDS: {label} | {med(xs):.0f} ({min(xs):.0f}-{max(xs):.0f}) | "
            f"{med(xs) * period:.0f} |"
        )
    ls = [x["ticks_per_s"] for x in dds["lockstep"]]
    print(
        f"| DDS in the loop (bridge + Python responder, loopback netns) | {med(ls):.0f} "
        f"({min(ls):.0f}-{max(ls):.0f}) | {med(ls) * period:.0f} |"
    )
    print()
    p50 = med([x["tick_ms_p50"] for x in dds["lockstep"]])
    p99 = med([x["tick_ms_p99"] for x in dds["lockstep"]])
    mx = max(x["tick_ms_max"] for x in dds["lockstep"])
    print(
        f"DDS lockstep tick wall time: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {mx:.1f} ms; "
        f"timeouts {sum(x['timeouts'] for x in dds['lockstep'])}."
    )
    rt = dds["realtime"]
    print(
        f"Real-time mode ({rt['seconds']:.0f} s, responder in the loop): real-time factor "
        f"{rt['real_time_factor']:.4f}; 5 ms pacer wake-up lateness p50 "
        f"{rt['lateness_ms_p50']:.3f} ms, p99 {rt['lateness_ms_p99']:.3f} ms, max "
        f"{rt['lateness_ms_max']:.1f} ms; {rt['late_ticks']} of {rt['pacer_ticks']} wake-ups "
        f"more than one chunk late; commands applied {rt['command_age_ms_mean']:.2f} ms "
        "(sim time) after their sensor stamp on average."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
