"""The identification's self-test over DDS across the robustness box and a little beyond
(issue 24): `launch_scripts/identify --sim` on each of bench/identify_sweep.py's variants —
the bridge plays the variant in lockstep, the node plays its excitation (harness) and stands
twice 180 deg apart, the bags are recorded, the offline identification runs on them. The
whole sweep runs inside one `unshare -n` (loopback up): no DDS packet leaves the host.
Writes bench/results/identify_selftest/sweep.json and table.md.

    .venv/bin/python bench/identify_selftest.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml
from reemc_tools import netns
from reemc_tools.identify.cli import main as identify
from reemc_tools.identify.selftest import TOL, fmt_row

from identify_sweep import SWEEP

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "identify_selftest"
HEADER = (
    "| variant | latency ms (err) | kp (err) | kd (err) | IMU roll, pitch deg (err) | "
    "payload, friction, noise | pass | wall |\n|---|---|---|---|---|---|---|---|\n"
)


def variant_yaml(row: tuple, path: Path) -> Path:
    name, lat_ms, kp, kd, roll, pitch, payload, mu, noise = row
    v = {
        "name": name,
        "latency_periods": lat_ms / 20.0,
        "kp_scale": kp,
        "kd_scale": kd,
        "imu_rpy_deg": [roll, pitch, 0.0],
        "payload_kg": payload,
        "friction": mu,
        "noise_scale": noise,
    }
    path.write_text(yaml.safe_dump(v))
    return path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="the first three variants only")
    p.add_argument("--excite-s", type=float, default=12.0)
    a = p.parse_args()
    netns.reexec_in_netns()
    if not netns.in_private_netns():
        print("identify_selftest: needs `unshare -n` (DDS stays on this host)", file=sys.stderr)
        return 2
    rows = SWEEP[:3] if a.quick else SWEEP
    results = []
    with tempfile.TemporaryDirectory() as d:
        for row in rows:
            v = variant_yaml(row, Path(d) / f"{row[0]}.yaml")
            out = Path(d) / f"out_{row[0]}"
            t0 = time.monotonic()
            rc = identify(
                ["--sim", "--variant", str(v), "--out", str(out), "--excite-s", str(a.excite_s)]
            )
            res: dict = {"name": row[0], "rc": rc, "wall_s": time.monotonic() - t0}
            if (out / "selftest.json").exists():
                res.update(json.loads((out / "selftest.json").read_text()))
            results.append(res)
            print(
                json.dumps({k: res.get(k) for k in ("name", "rc", "error", "pass", "wall_s")}),
                flush=True,
            )
    lines = [
        fmt_row(r) if "variant" in r else f"| {r['name']} | exit {r['rc']} | | | | | NO | |"
        for r in results
    ]
    table = HEADER + "\n".join(lines) + "\n"
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "sweep.json").write_text(json.dumps({"tolerance": TOL, "results": results}, indent=1))
    (OUT / "table.md").write_text(table)
    print(table)
    return 0 if all(r.get("pass") for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
