"""The harness leaves no process behind (issue 15.2).

An inner scenario starts the bridge, the node and a stray grandchild in a session of its own
(as a careless helper would), then hangs. Each process carries a marker in its environment.
Whether the helper times out or its starter is killed outright, no marked process may be left.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from reemc_tools import proctree

import _sil

MODULE = "test_harness_kill"
TOKEN_VAR = "REEMC_LEAK_TOKEN"


def marked(token: str) -> list[int]:
    """Live processes whose environment holds TOKEN_VAR=token."""
    needle = f"{TOKEN_VAR}={token}".encode()
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            env = Path(f"/proc/{d}/environ").read_bytes()
        except OSError:
            continue
        if needle in env.split(b"\0") and proctree.alive([int(d)]):
            out.append(int(d))
    return out


def _wait_gone(token: str, within_s: float = 5.0) -> list[int]:
    end = time.monotonic() + within_s
    while (left := marked(token)) and time.monotonic() < end:
        time.sleep(0.1)
    return left


def inner_hang() -> None:
    _sil.assert_netns()
    _sil.Bridge("--lockstep", "--wait-for-peer", "600")
    _sil.NodeProc(_sil.RANDOM_POLICY, "realtime")
    if os.environ.get("REEMC_LEAK_STRAY") == "1":
        # a stray that leaves the group on its own (a careless helper): only the tree walk
        # of a living starter finds it
        subprocess.Popen(["sleep", "600"], start_new_session=True)
    else:  # a helper's child: tied to its starter's life
        proctree.popen(["sleep", "600"])
    ready = os.environ.get("REEMC_LEAK_READY")
    if ready:
        Path(ready).write_text("ready")
    print("ready", flush=True)
    time.sleep(600)


def test_a_timed_out_helper_leaves_no_process(monkeypatch):
    token = uuid.uuid4().hex
    monkeypatch.setenv(TOKEN_VAR, token)
    monkeypatch.setenv("REEMC_LEAK_STRAY", "1")
    t0 = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        _sil.run_in_netns("inner_hang", 86, 12.0, MODULE)
    left = _wait_gone(token)
    assert not left, f"left running after the helper's timeout: {left}"
    print(f"timeout at 12 s, tree gone {time.monotonic() - t0 - 12.0:.1f} s later")


def test_a_killed_starter_takes_its_tree_with_it(monkeypatch, tmp_path):
    """SIGKILL the top process only: its descendants die with it (PR_SET_PDEATHSIG)."""
    token = uuid.uuid4().hex
    ready = tmp_path / "ready"
    monkeypatch.setenv(TOKEN_VAR, token)
    monkeypatch.setenv("REEMC_LEAK_READY", str(ready))
    code = f"import sys; sys.path.insert(0, {str(_sil.ROOT / 'tests')!r}); "
    code += f"import {MODULE} as t; t.inner_hang()"
    script = (
        "set -e; ip link set lo up; export ROS_DOMAIN_ID=87 SIM_BRIDGE_TEST_NETNS=1; "
        f"unset CYCLONEDDS_URI; exec {shlex.quote(sys.executable)} -c {shlex.quote(code)}"
    )
    err = (tmp_path / "inner.log").open("w")
    top = proctree.popen(["unshare", "-n", "bash", "-c", script], stdout=err, stderr=err)
    try:
        end = time.monotonic() + 60.0
        while not ready.exists() and time.monotonic() < end and top.poll() is None:
            time.sleep(0.1)
        assert ready.exists(), "did not start: " + (tmp_path / "inner.log").read_text()[-3000:]
        assert len(marked(token)) >= 4, marked(token)  # inner python, bridge, node, sleep
        os.kill(top.pid, signal.SIGKILL)  # the top only; nothing else is told
        top.wait()
        left = _wait_gone(token)
        assert not left, f"left running after their starter was killed: {left}"
    finally:
        proctree.stop(top, timeout_s=1.0)
        for p in marked(token):  # never leave them, even when the test fails
            os.kill(p, signal.SIGKILL)
