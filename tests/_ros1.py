"""A private ROS 1 graph for the cross-process tests (issue 32): one network namespace and one
Debian rosmaster in it, shared by a test module.

ROS 1 must never leave the host. `graph()` starts a holder process inside
`unshare -n bash -c 'ip link set lo up; exec python _ros1.py serve ...'` (only `lo` exists
there); the holder starts `rosmaster --core -p PORT` on a free port through
`reemc_tools.stack.Stack.rosmaster` (which refuses outside a private namespace, binds the master
to 127.0.0.1 with `ROS_IP`, and waits until it answers), prints its URI and keeps it up until
its stdin closes. Each test then runs its body in that namespace with `Ros1Graph.run_inner`
(`nsenter --net=/proc/<holder>/ns/net`, as `test_bridge_dds.run_in_netns` runs DDS bodies in
theirs), with `ROS_MASTER_URI=http://127.0.0.1:PORT`, `ROS_IP=127.0.0.1`, `ROS_HOSTNAME` unset,
`ROS_HOME` in the module's temporary directory. The holder and the master die with the test
process (`proctree`: parent-death signal), so nothing outlives a crashed run.

The conftest's `ros1_graph` fixture (module scope) is `graph()`.
"""

from __future__ import annotations

import contextlib
import os
import queue
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from reemc_tools import netns, proctree, stack

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: how long the holder may take to bring the master up (rosmaster: ~1 s on 2 busy cores)
MASTER_START_S = 30.0


class Ros1Graph:
    """The namespace (its holder's pid) and the master's URI; runs things inside it."""

    def __init__(self, holder: subprocess.Popen[str], uri: str, home: Path) -> None:
        self.holder = holder
        self.uri = uri
        self.home = home

    @property
    def pid(self) -> int:
        return self.holder.pid

    def env(self, **extra: str) -> dict[str, str]:
        """What a process in the graph gets: ROS_MASTER_URI, ROS_IP=127.0.0.1, no
        ROS_HOSTNAME, ROS_HOME and ROS_LOG_DIR in the module's directory, no CYCLONEDDS_URI."""
        env = stack.child_env(
            ros_distro=False, rust_log=None, ros_master_uri=self.uri, ros_log_dir=self.home / "log"
        )
        env["ROS_HOME"] = str(self.home)
        env.pop("CYCLONEDDS_URI", None)
        env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        env.update(extra)
        return env

    def argv(self, argv: list[str]) -> list[str]:
        """`argv` run inside the graph's network namespace."""
        return netns.join_netns_argv(self.pid, argv)

    def run_inner(self, module: str, inner: str, timeout: float = 180.0) -> str:
        """Run `module.inner()` (a module of tests/) inside the namespace, niced; it must exit 0
        (its output is shown on failure and returned)."""
        code = f"import sys; sys.path.insert(0, {str(HERE)!r}); import {module} as t; t.{inner}()"
        cmd = ["nice", "-n", "10", sys.executable, "-c", code]
        r = proctree.run(
            self.argv(cmd),
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=HERE,
            env=self.env(ROS1_TEST_NETNS="1"),
        )
        out = r.stdout + r.stderr
        assert r.returncode == 0, f"{inner} failed in the ROS 1 namespace:\n{out[-8000:]}"
        return out


def _read_line(stream: Any, timeout_s: float) -> str:
    """One line of `stream`, or "" after `timeout_s` (a reader thread: pipes have no timeout)."""
    q: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: q.put(stream.readline()), daemon=True).start()
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        return ""


@contextlib.contextmanager
def graph(home: Path) -> Iterator[Ros1Graph]:
    """A private network namespace with a rosmaster up in it, for the `with` block."""
    if not netns.unshare_available():
        pytest.skip("needs `unshare -n` (root or user namespaces) to keep ROS 1 off the network")
    home.mkdir(parents=True, exist_ok=True)
    serve = f"{shlex.quote(sys.executable)} {shlex.quote(str(Path(__file__)))} serve"
    env = stack.child_env(ros_distro=False, rust_log=None, ros_log_dir=home / "log")
    env["ROS_HOME"] = str(home)
    holder = proctree.popen(
        ["unshare", "-n", "bash", "-c", f"ip link set lo up && exec {serve}"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=(home / "holder.log").open("w"),
        text=True,
        env=env,
        cwd=home,
    )
    try:
        line = _read_line(holder.stdout, MASTER_START_S)
        if not line.startswith("MASTER "):
            proctree.stop(holder, timeout_s=2.0)
            log = (home / "holder.log").read_text(errors="replace")
            raise AssertionError(f"no rosmaster in the namespace ({line!r}):\n{log[-4000:]}")
        yield Ros1Graph(holder, line.split()[1], home)
    finally:
        if holder.stdin is not None:
            with contextlib.suppress(OSError):
                holder.stdin.close()  # the holder stops the master and exits
        try:
            holder.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            proctree.stop(holder, timeout_s=2.0)


def assert_in_graph() -> None:
    """Inner bodies run in the graph's namespace (only lo) with a loopback master."""
    assert os.environ.get("ROS1_TEST_NETNS") == "1", "run through Ros1Graph.run_inner"
    assert netns.in_private_netns(), netns.interfaces()
    assert os.environ["ROS_MASTER_URI"].startswith("http://127.0.0.1:")
    assert os.environ["ROS_IP"] == "127.0.0.1"
    assert "ROS_HOSTNAME" not in os.environ


def tool(*argv: str, timeout_s: float = 30.0) -> str:
    """A ROS 1 command-line tool's stdout (`rostopic`, `rosnode`); it must exit 0."""
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, check=False)
    assert r.returncode == 0, f"{argv} exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
    return r.stdout


def wait_registered(node: str, topic: str, timeout_s: float = 60.0) -> None:
    """Until the master at ROS_MASTER_URI lists `node` as a publisher of `topic`."""
    from sim_bridge import ros1

    uri = os.environ["ROS_MASTER_URI"]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        pubs, _subs, _srvs = ros1.master_call(uri, "getSystemState")
        if node in dict(pubs).get(topic, []):
            return
        time.sleep(0.1)
    raise AssertionError(f"{node} never registered {topic} with the master")


def _serve() -> int:
    """The holder: in the namespace, a rosmaster until stdin closes (or SIGTERM)."""
    import signal

    def on_term(signum: int, frame: object) -> None:
        del signum, frame
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, on_term)
    home = Path(os.environ["ROS_HOME"])
    with stack.Stack(stack.child_env(ros_distro=False, rust_log=None)) as st:
        t0 = time.monotonic()
        st.rosmaster(log=home / "rosmaster.log")
        print(f"MASTER {st.master_uri}", flush=True)
        print(f"rosmaster up in {time.monotonic() - t0:.2f} s", file=sys.stderr, flush=True)
        sys.stdin.read()  # until the test process closes it (or dies)
    return 0


if __name__ == "__main__" and sys.argv[1:] == ["serve"]:
    sys.exit(_serve())
