"""Shared helpers of the benchmark scripts: percentiles, machine facts, CPU load sampling."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"


def stats_us(samples_ns: Sequence[float] | np.ndarray) -> dict[str, float]:
    """p50/p90/p99/p99.9/max/min/mean in microseconds from nanosecond samples."""
    a = np.asarray(samples_ns, dtype=np.float64) / 1e3
    if a.size == 0:
        return {"n": 0}
    q = np.percentile(a, [50, 90, 99, 99.9])
    return {
        "n": int(a.size),
        "p50": float(q[0]),
        "p90": float(q[1]),
        "p99": float(q[2]),
        "p999": float(q[3]),
        "max": float(a.max()),
        "min": float(a.min()),
        "mean": float(a.mean()),
    }


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_flags() -> list[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                f = line.split(":", 1)[1].split()
                return [x for x in ("avx2", "fma", "avx512f", "avx512vl", "avx512bw") if x in f]
    except OSError:
        pass
    return []


def _proc_cpu_ticks() -> dict[int, tuple[str, int]]:
    out: dict[int, tuple[str, int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            s = (d / "stat").read_text()
            comm = s[s.index("(") + 1 : s.rindex(")")]
            f = s[s.rindex(")") + 2 :].split()
            out[int(d.name)] = (comm, int(f[11]) + int(f[12]))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
        return raw.replace(b"\0", b" ").decode(errors="replace").strip()[:160]
    except OSError:
        return ""


class LoadProbe:
    """Load average and the CPU used by every process (ours and others) over an interval."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.load0 = os.getloadavg()
        self.ticks0 = _proc_cpu_ticks()

    def finish(self, own_pids: Sequence[int] = ()) -> dict[str, Any]:
        dt = time.monotonic() - self.t0
        hz = os.sysconf("SC_CLK_TCK")
        ticks1 = _proc_cpu_ticks()
        busy: list[dict[str, Any]] = []
        for pid, (comm, t1) in ticks1.items():
            t0 = self.ticks0.get(pid, (comm, 0))[1]
            cores = (t1 - t0) / hz / dt if dt > 0 else 0.0
            if cores >= 0.05:
                busy.append({"pid": pid, "cores": round(cores, 3), "cmd": _cmdline(pid) or comm})
        busy.sort(key=lambda x: -x["cores"])
        me = os.getpid()
        others = [b for b in busy if b["pid"] != me and b["pid"] not in own_pids]
        return {
            "seconds": round(dt, 2),
            "loadavg_start": [round(x, 2) for x in self.load0],
            "loadavg_end": [round(x, 2) for x in os.getloadavg()],
            "other_processes_cores": round(sum(b["cores"] for b in others), 3),
            "busiest": busy[:6],
        }


def machine() -> dict[str, Any]:
    import sys

    info: dict[str, Any] = {
        "cpu": cpu_model(),
        "nproc": os.cpu_count(),
        "simd": cpu_flags(),
        "kernel": platform.release(),
        "python": sys.version.split()[0],
        "loadavg": [round(x, 2) for x in os.getloadavg()],
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    try:
        info["rustc"] = subprocess.run(
            ["rustc", "--version"], capture_output=True, text=True, timeout=10, check=False
        ).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        info["rustc"] = "unknown"
    try:
        info["git_commit"] = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
            cwd=REPO,
        ).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        info["git_commit"] = "unknown"
    return info


def write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1) + "\n")


def rss_kib(pid: int) -> tuple[int, int] | None:
    """(VmRSS, VmHWM) in KiB of a live process, None when it is gone."""
    try:
        rss = hwm = 0
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1])
            elif line.startswith("VmHWM:"):
                hwm = int(line.split()[1])
        return rss, hwm
    except (OSError, ValueError):
        return None


def cpu_ns(pid: int) -> int | None:
    """Nanoseconds on CPU of all threads of a live process (/proc/<pid>/task/*/schedstat)."""
    total = 0
    try:
        for t in Path(f"/proc/{pid}/task").iterdir():
            try:
                total += int((t / "schedstat").read_text().split()[0])
            except (OSError, ValueError, IndexError):
                continue
    except OSError:
        return None
    return total
