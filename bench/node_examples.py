"""Run policy_node's own latency example (reused, not duplicated) and its criterion bench, and
store their figures as JSON.

    python bench/node_examples.py --n 300000 --out bench/results/node_examples.json [--criterion]

The latency example also times every shipped policy (`weights/reemc_walk_*`) side by side, each
with its own network size (v1 is 128 x 4, v2 256 x 4), beside `weights/random_init`.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from reemc_tools import proctree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, write_json  # noqa: E402

LINE = re.compile(
    r"^(?:mlp\s+\((?P<arch>.+?)\s*\)|tick[^:]*):\s+"
    r"p50 (?P<p50>[\d.]+) µs\s+p90 (?P<p90>[\d.]+)"
    r"\s+p99 (?P<p99>[\d.]+)\s+min (?P<min>[\d.]+)"
)
CRIT = re.compile(
    r"^(?P<name>\S+)\s+time:\s+\[(?P<lo>[\d.]+) (?P<u1>\S+) (?P<mid>[\d.]+) (?P<u2>\S+)"
    r" (?P<hi>[\d.]+) (?P<u3>\S+)\]"
)
UNIT = {"ns": 1e-3, "µs": 1.0, "us": 1.0, "ms": 1e3}
POLICY = re.compile(
    r"^policy (?P<name>\S+) \((?P<shape>[^,]+), (?P<kb>[\d.]+) kB\) (?P<what>mlp|tick):\s+"
    r"p50 (?P<p50>[\d.]+) µs\s+p90 (?P<p90>[\d.]+)"
    r"\s+p99 (?P<p99>[\d.]+)\s+min (?P<min>[\d.]+)"
)


def shipped_policies() -> list[Path]:
    return sorted(
        d for d in (REPO / "weights").glob("reemc_walk_*") if (d / "policy.json").is_file()
    )


def latency_example(n: int, timeout: float, policies: list[Path]) -> dict[str, Any]:
    exe = REPO / "target" / "release" / "examples" / "latency"
    if not exe.exists():
        raise SystemExit(f"{exe} missing: cargo build --release -p policy_node --example latency")
    rel = [str(p.relative_to(REPO)) for p in policies]
    r = proctree.run(  # a timeout ends cargo and what it started
        [str(exe), str(n), *rel],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=True,
        cwd=REPO,
    )
    out: dict[str, Any] = {
        "command": " ".join(["target/release/examples/latency", str(n), *rel]),
        "rows": {},
        "policies": {},
    }
    for line in r.stdout.splitlines():
        if line.startswith("cpu dispatch"):
            out["dispatch"] = line.split(":", 1)[1].strip()
        if pm := POLICY.match(line.strip()):
            e = out["policies"].setdefault(
                pm["name"], {"shape": pm["shape"], "weights_kb": float(pm["kb"])}
            )
            e[pm["what"]] = {k: float(pm[k]) for k in ("p50", "p90", "p99", "min")}
            continue
        m = LINE.match(line.strip())
        if m:
            key = f"mlp {m['arch']}" if m["arch"] else "tick_walking"
            out["rows"][key] = {k: float(m[k]) for k in ("p50", "p90", "p99", "min")}
    if not out["rows"]:
        raise SystemExit(f"unexpected output of the latency example:\n{r.stdout}")
    return out


def criterion(timeout: float) -> dict[str, Any]:
    r = proctree.run(  # a timeout ends cargo and what it started
        [
            "cargo",
            "bench",
            "-p",
            "policy_node",
            "-p",
            "reemc_bench",
            "--bench",
            "tick",
            "--",
            "--noplot",
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=True,
        cwd=REPO,
    )
    res: dict[str, Any] = {"command": "cargo bench -p policy_node --bench tick", "us": {}}
    name = None
    for line in r.stdout.splitlines():
        s = line.strip()
        m = CRIT.match(s)
        if m is None and s and not s.startswith(("time:", "change:", "Found", "Benchmarking")):
            name = s.split()[0]
        if m is None and s.startswith("time:") and name:
            m = CRIT.match(f"{name} {s}")
        if m:
            f = [
                float(m[k]) * UNIT.get(m[u], float("nan"))
                for k, u in (("lo", "u1"), ("mid", "u2"), ("hi", "u3"))
            ]
            res["us"][m["name"]] = f
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n", type=int, default=300000)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--criterion", action="store_true")
    p.add_argument("--timeout", type=float, default=300)
    a = p.parse_args()
    policies = [*shipped_policies(), REPO / "weights" / "random_init"]
    res: dict[str, Any] = {"latency_example": latency_example(a.n, a.timeout, policies)}
    if a.criterion:
        res["criterion"] = criterion(a.timeout)
    write_json(a.out, res)
    for k, v in res["latency_example"]["rows"].items():
        print(f"{k:24s} p50 {v['p50']:.2f} µs p99 {v['p99']:.2f}")
    for k, v in res["latency_example"]["policies"].items():
        print(
            f"{k:16s} {v['shape']:24s} mlp p50 {v['mlp']['p50']:.2f} µs,"
            f" tick {v['tick']['p50']:.2f}"
        )


if __name__ == "__main__":
    main()
