"""Keep DDS on this host: run a program inside a private network namespace (`unshare -n`).

Inside a fresh namespace only `lo` exists, so no DDS packet (discovery or data) can reach a real
network interface whatever the DDS configuration says. Where `unshare -n` is not permitted the
tools fall back to the loopback-only DDS configuration (RustDDS pinned to 127.0.0.1, Cyclone
via `sim_bridge/cyclone-loopback.xml`) and say so.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

ENV_FLAG = "REEMC_NETNS"


def interfaces() -> list[str]:
    """Network interfaces of the current namespace (/proc/net/dev follows the namespace;
    /sys/class/net does not unless sysfs is remounted)."""
    try:
        lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    except OSError:
        return []
    return sorted(ln.split(":", 1)[0].strip() for ln in lines if ":" in ln)


def interface_counters() -> dict[str, tuple[int, int]]:
    """Interface -> (rx packets, tx packets) of the current namespace."""
    out = {}
    for ln in Path("/proc/net/dev").read_text().splitlines()[2:]:
        name, _, rest = ln.partition(":")
        f = rest.split()
        out[name.strip()] = (int(f[1]), int(f[9]))
    return out


def in_private_netns() -> bool:
    """Only loopback here: nothing sent can leave the host."""
    return interfaces() == ["lo"]


def unshare_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True, check=False)
    return r.returncode == 0


def reexec_in_netns(argv: Sequence[str] | None = None) -> None:
    """Re-run this process inside `unshare -n` with lo up (does not return), or return at once
    when already inside one or when namespaces are not permitted (after saying so)."""
    if in_private_netns() or os.environ.get(ENV_FLAG) == "0":
        return
    if not unshare_available():
        print(
            "*** `unshare -n` is not permitted here: running in the host's network namespace "
            "with loopback-only DDS configuration (no private namespace). ***",
            file=sys.stderr,
        )
        os.environ[ENV_FLAG] = "0"
        return
    args = list(argv if argv is not None else [sys.executable, *sys.argv])
    script = f"ip link set lo up && export {ENV_FLAG}=1 && exec " + " ".join(
        shlex.quote(a) for a in args
    )
    os.execvp("unshare", ["unshare", "-n", "bash", "-c", script])


def join_netns_argv(pid: int, argv: Sequence[str]) -> list[str]:
    """argv that runs `argv` inside the network namespace of process `pid` (nsenter)."""
    return ["nsenter", f"--net=/proc/{pid}/ns/net", "env", f"{ENV_FLAG}=1", *argv]


def udp_receive_errors() -> int:
    """UDP datagrams this namespace dropped for a full socket buffer (RcvbufErrors)."""
    lines = [
        ln.split()
        for ln in Path("/proc/net/snmp").read_text().splitlines()
        if ln.startswith("Udp:")
    ]
    if len(lines) < 2:
        return 0
    return int(dict(zip(lines[0][1:], lines[1][1:], strict=True)).get("RcvbufErrors", 0))
