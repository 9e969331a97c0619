"""No DDS packet leaves the host: measured, not assumed.

Every DDS test already runs inside `unshare -n` (only `lo` exists, so nothing *can* leave). This
test checks the project's own configuration on top of that: inside a private namespace it adds a
veth pair with an address and a default route — a stand-in for the host's real NIC, where
default DDS settings multicast discovery and even user data — and counts the packets sent on it
(/proc/net/dev TX counters; IPv6 is disabled on it so the kernel's own ND/MLD chatter does not
count) while the demo runs the bridge, the Rust node and the bag recorder over DDS.

After it, two positive controls show the counter would have seen a leak: a plain UDP multicast
datagram, and a Cyclone participant started with the library's defaults (no loopback config) —
both must show up on the veth. Then the project's run must send 0 packets there.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _sil

MODULE = "test_no_leak"
ROOT = Path(__file__).resolve().parent.parent


def _sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def _tx(dev: str) -> int:
    from reemc_tools.netns import interface_counters

    return interface_counters()[dev][1]


class Capture:
    """Every frame arriving at veth1 (the far end of veth0), via an AF_PACKET socket."""

    def __init__(self, dev: str) -> None:
        import socket
        import threading

        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(3))
        self.sock.bind((dev, 0))
        self.sock.settimeout(0.1)
        self.frames: list[bytes] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.frames.append(self.sock.recv(65535))
            except TimeoutError:
                continue

    def stop(self) -> list[str]:
        self._stop.set()
        self._t.join()
        self.sock.close()
        return [describe(f) for f in self.frames]


def describe(frame: bytes) -> str:
    """ethertype / IPv4 protocol, destination and port of one Ethernet frame."""
    import ipaddress

    et = int.from_bytes(frame[12:14], "big")
    if et == 0x0806:
        return "ARP"
    if et != 0x0800:
        return f"ethertype 0x{et:04x}"
    ihl = (frame[14] & 0x0F) * 4
    proto = frame[23]
    dst = ipaddress.IPv4Address(frame[30:34])
    if proto == 17:
        port = int.from_bytes(frame[14 + ihl + 2 : 14 + ihl + 4], "big")
        return f"UDP to {dst}:{port} ({len(frame)} B)"
    return {2: "IGMP", 1: "ICMP", 6: "TCP"}.get(proto, f"IP proto {proto}") + f" to {dst}"


def inner_no_packet_on_a_real_interface() -> None:
    from reemc_tools.netns import interfaces

    assert os.environ.get("SIM_BRIDGE_TEST_NETNS") == "1"
    assert interfaces() == ["lo"], "must start in a fresh namespace"
    for conf in ("all", "default"):
        Path(f"/proc/sys/net/ipv6/conf/{conf}/disable_ipv6").write_text("1")
    _sh("ip", "link", "add", "veth0", "type", "veth", "peer", "name", "veth1")
    _sh("ip", "addr", "add", "10.213.0.1/24", "dev", "veth0")
    _sh("ip", "link", "set", "veth0", "up")
    _sh("ip", "link", "set", "veth1", "up")
    _sh("ip", "route", "add", "default", "via", "10.213.0.2", "dev", "veth0")
    time.sleep(1.0)

    # the project: demo = sim_bridge + policy_node + recorder over DDS, lockstep, 8 s sim time
    out = Path(tempfile.mkdtemp()) / "demo"
    cap = Capture("veth1")
    t0 = _tx("veth0")
    lo0 = _tx("lo")
    r = subprocess.run(
        [
            *_sil.demo_argv(out, _sil.RANDOM_POLICY),
            "--script",
            "stand:3:0,0,0;walk:5:0.5,0,0",
            "--no-bag",
        ],
        env=dict(os.environ, REEMC_NETNS="0"),  # stay in this namespace (with the veth)
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "HOST namespace" in r.stdout  # it ran here, next to veth0
    import json

    stats = json.loads((out / "bridge_stats.json").read_text())
    assert stats["ticks"] == 400, stats
    assert stats["lockstep_timeouts"] == 0, stats
    leaked = _tx("veth0") - t0
    on_lo = _tx("lo") - lo0
    frames = cap.stop()
    assert on_lo > 1000, f"only {on_lo} packets on lo: did the run happen over DDS?"
    assert leaked == 0, f"{leaked} packets left through veth0 during the project's run: {frames}"

    # control 1: a multicast datagram leaves through veth0 and is counted
    import socket

    t0 = _tx("veth0")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(b"x", ("239.255.0.1", 7400))
    s.close()
    time.sleep(0.3)
    c1 = _tx("veth0") - t0
    assert c1 >= 1, "the TX counter did not see a multicast datagram"

    # control 2: Cyclone with its defaults picks veth0 and multicasts discovery on it
    t0 = _tx("veth0")
    env = {k: v for k, v in os.environ.items() if k != "CYCLONEDDS_URI"}
    code = (
        "import os, time; from cyclonedds.domain import DomainParticipant; "
        "dp = DomainParticipant(int(os.environ['ROS_DOMAIN_ID'])); time.sleep(2)"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=60)
    c2 = _tx("veth0") - t0
    assert c2 >= 1, "a default-config Cyclone participant sent nothing on veth0?"

    print(
        f"ok no leak: controls {c1} (UDP multicast) and {c2} (default Cyclone) packets seen on "
        f"veth0; the project's run: {leaked} on veth0, {on_lo} on lo"
    )


def test_no_dds_packet_leaves_through_a_real_interface():
    out = _sil.run_in_netns("inner_no_packet_on_a_real_interface", 78, 400, MODULE)
    assert "ok no leak" in out
    print(out.strip().splitlines()[-1])
