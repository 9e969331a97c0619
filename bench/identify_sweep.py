"""The identification's accuracy across the robustness box and a little beyond (issue 24).

Each variant: a harness recording (12 s excitation) and, where the variant can stand still on
the default pose (kp >= 0.9 in our MJCF: below, the open-loop STANDING pose sinks and falls),
a standing one (8 s at rest), both from the bridge's own `Sim` (offline: no DDS, no node; the
excitation's shape is `reemc_tools.identify.synthetic.multisine`, the oracle of the node's),
written as rosbag2 and fed to `launch_scripts/identify`'s CLI. Writes
bench/results/identify_sweep/sweep.json and table.md.

    .venv/bin/python bench/identify_sweep.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from reemc_tools.identify.cli import main as identify
from reemc_tools.identify.synthetic import record, write_bag
from sim_bridge.variant import Variant

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "identify_sweep"
TOL = {"latency_ms": 5.0, "kp_rel": 0.10, "kd_rel": 0.10, "imu_deg": 0.3}

#: name, latency (ms, on the 5 ms physics grid the bridge plays), kp, kd, imu roll, pitch,
#: payload kg, friction, noise scale
SWEEP = [
    ("nominal", 0, 1.0, 1.0, 0.0, 0.0, 0.0, None, 1.0),
    ("soft-fast", 0, 0.5, 0.6, 0.0, 0.0, 0.0, None, 1.0),
    ("slow-stiff-tilted", 60, 1.6, 1.5, 4.0, -4.0, 15.0, 0.3, 1.0),
    ("late-underdamped", 40, 1.0, 0.6, -4.0, 4.0, 0.0, 1.25, 0.5),
    ("noisy", 15, 0.9, 1.2, 2.0, -1.5, 5.0, None, 2.0),
    ("corner", 25, 1.3, 0.8, -3.0, -3.0, 8.0, 0.6, 1.0),
    ("soft-late", 35, 0.7, 1.0, 0.0, 0.0, 0.0, None, 1.0),
    ("stiff-damped", 35, 1.5, 1.5, 3.0, 3.0, 0.0, None, 0.0),
]


def run_one(row: tuple, tmp: Path) -> dict:
    name, lat_ms, kp, kd, roll, pitch, payload, mu, noise = row
    v = Variant(
        name=name,
        latency_periods=lat_ms / 20.0,
        kp_scale=kp,
        kd_scale=kd,
        imu_rpy_deg=(roll, pitch, 0.0),
        payload_kg=payload,
        friction=mu,
        noise_scale=noise,
    )
    bags = [tmp / name / "harness"]
    write_bag(record(v, harness=True, excite_s=12.0, seed=1), bags[0])
    stands = kp >= 0.9
    if stands:
        bags.append(tmp / name / "stand")
        write_bag(record(v, harness=False, excite_s=0.0, rest_s=9.0, after_s=0.0, seed=2), bags[1])
    out = tmp / name / "out"
    t0 = time.monotonic()
    rc = identify([str(b) for b in bags] + ["--out", str(out)])
    wall = time.monotonic() - t0
    res: dict = {"variant": v.to_dict(), "rc": rc, "wall_s": wall, "stands": stands}
    if rc != 0:
        return res
    ident = json.loads((out / "identification.json").read_text())
    res["identified"] = {
        k: ident.get(k) for k in ("latency_s", "kp_scale", "kd_scale", "imu_rpy_deg")
    }
    err = {
        "latency_ms": ident["latency_s"] * 1000 - lat_ms,
        "kp_rel": ident["kp_scale"] / kp - 1,
        "kd_rel": ident["kd_scale"] / kd - 1,
    }
    if ident["imu_rpy_deg"] is not None:
        err["roll_deg"] = ident["imu_rpy_deg"][0] - roll
        err["pitch_deg"] = ident["imu_rpy_deg"][1] - pitch
    res["error"] = err
    res["pass"] = (
        abs(err["latency_ms"]) <= TOL["latency_ms"]
        and abs(err["kp_rel"]) <= TOL["kp_rel"]
        and abs(err["kd_rel"]) <= TOL["kd_rel"]
        and all(abs(err.get(k, 0.0)) <= TOL["imu_deg"] for k in ("roll_deg", "pitch_deg"))
    )
    return res


def table(results: list[dict]) -> str:
    lines = [
        "| variant | latency ms (err) | kp (err) | kd (err) | IMU roll, pitch deg (err) | "
        "payload, friction, noise | pass |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        v = r["variant"]
        if r["rc"] != 0:
            lines.append(f"| {v['name']} | identify exit {r['rc']} | | | | | no |")
            continue
        e = r["error"]
        imu = (
            f"{v['imu_rpy_deg'][0]:g}, {v['imu_rpy_deg'][1]:g} "
            f"({e['roll_deg']:+.2f}, {e['pitch_deg']:+.2f})"
            if "roll_deg" in e
            else f"{v['imu_rpy_deg'][0]:g}, {v['imu_rpy_deg'][1]:g} (cannot stand: not measured)"
        )
        lines.append(
            f"| {v['name']} | {v['latency_periods'] * 20:g} ({e['latency_ms']:+.1f}) | "
            f"{v['kp_scale']:g} ({100 * e['kp_rel']:+.1f} %) | "
            f"{v['kd_scale']:g} ({100 * e['kd_rel']:+.1f} %) | {imu} | "
            f"{v['payload_kg']:g} kg, {v['friction'] if v['friction'] is not None else 'MJCF'}, "
            f"{v['noise_scale']:g}x | {'yes' if r['pass'] else 'NO'} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="the first three variants only")
    a = p.parse_args()
    rows = SWEEP[:3] if a.quick else SWEEP
    results = []
    with tempfile.TemporaryDirectory() as d:
        for row in rows:
            r = run_one(row, Path(d))
            results.append(r)
            print(
                json.dumps({"name": row[0], **{k: r.get(k) for k in ("error", "pass", "wall_s")}}),
                flush=True,
            )
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "sweep.json").write_text(json.dumps({"tolerance": TOL, "results": results}, indent=1))
    (OUT / "table.md").write_text(table(results))
    print(table(results))
    ok = all(r.get("pass") for r in results)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
