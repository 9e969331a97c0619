"""Starting and stopping the stack: sim_bridge, policy_node and what runs beside them (issue 31).

The one owner of how the project's processes are started, for the demo, the preflight's
scenarios, the identification's self-test, the soak and the cross-process tests:

* `node_binary()`: which `policy_node` runs (`POLICY_NODE_BIN`, else the release build, else the
  debug build; `build=True` builds the debug one when there is none);
* `node_argv()`, `bridge_argv()`: their command lines;
* `child_env()`: the environment they get (`ROS_DISTRO`, `RUST_LOG`'s default, `RUST_LOG`);
* `Stack`: the processes of one run in the order they started, each with its log file, started
  by `proctree.popen` (a session of its own, killed by the kernel if the starter dies) and
  ended by one `stop()`, in reverse order (the node before the bridge it talks to), each with
  its own signal and grace, its whole process tree at the end (`proctree.stop`).

A transport that needs a process of its own (a ROS 1 `rosmaster`) is one more `Stack.start`
before the bridge: it is stopped last. For ROS 1 (issue 32):

* `rosmaster_argv(port)`: Debian's `rosmaster --core -p PORT` (no rosout, no parameters
  loaded: what `roscore` adds is not needed by the node or the bridge);
* `child_env(ros_master_uri=...)`: `ROS_MASTER_URI`, `ROS_IP=127.0.0.1`, `ROS_HOSTNAME`
  removed (rospy, rosmaster and the ROS 1 tools then bind to loopback), `ROS_LOG_DIR`;
* `Stack.rosmaster(port, log)`: starts it as the stack's first process (so it is stopped
  last), inside a private network namespace only (`netns.in_private_netns`: ROS 1 must not
  leave the host), waits until it answers `getSystemState` (bounded) and points the stack's
  environment at it, so every process started after it joins that master;
* `free_port()`: a TCP port free on loopback now.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal

from sim_bridge import ros1

from reemc_tools import netns, proctree
from reemc_tools.topics import ROOT

#: the node's log filter unless the caller's environment names one: DDS libraries' chatter off
RUST_LOG = "info,rustdds=error,ros2_client=warn"
#: the ROS 2 distribution the node reports (its type hashes follow it)
ROS_DISTRO = "jazzy"
#: the bridge program
BRIDGE_MODULE = "sim_bridge.cli"

NODE = "policy_node"
BRIDGE = "sim_bridge"
ROSMASTER = "rosmaster"
#: how long `Stack.rosmaster` waits for the master to answer (it takes ~1 s on 2 busy cores)
ROSMASTER_READY_S = 15.0


def node_binary(build: bool = False) -> Path:
    """The `policy_node` to run: `POLICY_NODE_BIN`, target/release, target/debug. None there:
    with `build`, `cargo build -p policy_node --bins` (debug) and that one, else
    FileNotFoundError."""
    for p in (
        os.environ.get("POLICY_NODE_BIN", ""),
        str(ROOT / "target" / "release" / NODE),
        str(ROOT / "target" / "debug" / NODE),
    ):
        if p and Path(p).exists():
            return Path(p)
    if build:
        subprocess.run(["cargo", "build", "-p", NODE, "--bins"], cwd=ROOT, check=True)
        return ROOT / "target" / "debug" / NODE
    raise FileNotFoundError("policy_node not built: cargo build --release -p policy_node")


def node_argv(
    policy: Path | str | None,
    mode: str | None = "lockstep",
    params: Iterable[str] = (),
    *,
    flags: Sequence[str] = (),
    ros_args: Sequence[str] = (),
    binary: Path | str | None = None,
) -> list[str]:
    """`policy_node [--policy-dir POLICY] [--mode MODE] FLAGS [-p NAME=VALUE ...] ROS_ARGS`.

    `policy` or `mode` None: the flag is left out (the node's parameters decide); `flags` are
    more of the node's own (`--use-sim-time`, `--params-file FILE`); `ros_args` go last
    (`--ros-args -p name:=value ...`); `binary` None: `node_binary()`."""
    argv = [str(binary if binary is not None else node_binary())]
    if policy is not None:
        argv += ["--policy-dir", str(policy)]
    if mode is not None:
        argv += ["--mode", mode]
    argv += flags
    for p in params:
        argv += ["-p", p]
    return argv + list(ros_args)


def bridge_argv(*args: str, module: str = BRIDGE_MODULE) -> list[str]:
    """`python -m sim_bridge.cli ARGS` with this interpreter (`module`: a stand-in)."""
    return [sys.executable, "-m", module, *args]


def child_env(
    base: Mapping[str, str] | None = None,
    *,
    ros_distro: bool = True,
    rust_log: Literal["default", "force"] | None = "default",
    ros_master_uri: str | None = None,
    ros_log_dir: Path | str | None = None,
) -> dict[str, str]:
    """The environment the bridge and the node get: `base` (default: this process's now),
    `ROS_DISTRO` (unless `ros_distro` is false) and `RUST_LOG`: `"default"` sets `RUST_LOG`
    unless `base` has one, `"force"` sets it whatever `base` says, None leaves it alone.

    ROS 1: `ros_master_uri` sets `ROS_MASTER_URI` to it, `ROS_IP` to 127.0.0.1 and removes
    `ROS_HOSTNAME` (which would win over `ROS_IP`); `ros_log_dir` sets `ROS_LOG_DIR` (where
    rosmaster and rospy write their log files; default `~/.ros/log`)."""
    env = dict(os.environ if base is None else base)
    if ros_distro:
        env["ROS_DISTRO"] = ROS_DISTRO
    if rust_log == "force":
        env["RUST_LOG"] = RUST_LOG
    elif rust_log == "default":
        env.setdefault("RUST_LOG", RUST_LOG)
    if ros_master_uri is not None:
        env["ROS_MASTER_URI"] = ros_master_uri
        env["ROS_IP"] = ros1.LOOPBACK
        env.pop("ROS_HOSTNAME", None)
    if ros_log_dir is not None:
        env["ROS_LOG_DIR"] = str(ros_log_dir)
    return env


def rosmaster_argv(port: int) -> list[str]:
    """Debian's `rosmaster --core -p PORT` (`rosmaster` from PATH: /usr/bin, python3-rosmaster)."""
    return [ROSMASTER, "--core", "-p", str(port)]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the kernel's choice; free until someone binds it)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((ros1.LOOPBACK, 0))
        return int(s.getsockname()[1])


class RosmasterError(RuntimeError):
    """The rosmaster could not be started (not installed, not in a private namespace, exited,
    or not answering in time)."""


@dataclass
class Proc:
    """One started program: its `Popen`, its log, and how it is asked to stop."""

    name: str
    argv: list[str]
    popen: subprocess.Popen[bytes]
    log_path: Path | None = None
    stop_signal: int = signal.SIGTERM
    stop_timeout_s: float = 10.0
    _log: IO[bytes] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def poll(self) -> int | None:
        return self.popen.poll()

    def wait(self, timeout: float | None = None) -> int:
        return self.popen.wait(timeout=timeout)

    def send_signal(self, sig: int) -> None:
        self.popen.send_signal(sig)

    def stop(self, timeout_s: float | None = None, sig: int | None = None) -> int:
        """Ask it to stop (`sig`, default its `stop_signal`), wait up to `timeout_s` (default
        its `stop_timeout_s`), then end its whole tree; close its log. Returns its exit
        status (again once it ended: what is left of its session is ended, nothing else)."""
        rc = proctree.stop(
            self.popen,
            timeout_s=self.stop_timeout_s if timeout_s is None else timeout_s,
            sig=self.stop_signal if sig is None else sig,
        )
        self.close_log()
        return rc

    def close_log(self) -> None:
        if self._log is not None and not self._log.closed:
            self._log.close()

    def log(self) -> str:
        """What it wrote so far ("" without a log file)."""
        if self._log is not None and not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace") if self.log_path else ""


def _wait_for_master(p: Proc, uri: str, ready_s: float) -> None:
    """Until the master at `uri` answers; RosmasterError if `p` exits or `ready_s` passes."""
    end = time.monotonic() + ready_s
    while True:
        if p.poll() is not None:
            raise RosmasterError(f"rosmaster exited {p.returncode} before answering:\n{p.log()}")
        try:
            ros1.wait_for_master(uri, timeout_s=min(0.5, max(0.0, end - time.monotonic())))
            return
        except TimeoutError as e:
            if time.monotonic() >= end:
                raise RosmasterError(f"{e}\n{p.log()[-2000:]}") from e


class Stack:
    """The processes of one run, in the order they started; `stop()` ends them in reverse.

    `env` (default `child_env()` now, before the caller changes its own environment) and `cwd`
    are every process's unless `start` is given its own."""

    def __init__(self, env: Mapping[str, str] | None = None, cwd: Path | str | None = None) -> None:
        self.env = dict(env) if env is not None else child_env()
        self.cwd = cwd
        self.procs: list[Proc] = []
        self.master_uri: str | None = None  # `rosmaster()`'s

    def start(
        self,
        name: str,
        argv: Sequence[str],
        log: Path | None = None,
        *,
        env: Mapping[str, str] | None = None,
        cwd: Path | str | None = None,
        stop_signal: int = signal.SIGTERM,
        stop_timeout_s: float = 10.0,
    ) -> Proc:
        """Start `argv` (`proctree.popen`): stdout and stderr into `log` (truncated), or
        stdout to /dev/null and stderr inherited when `log` is None."""
        f = log.open("wb") if log is not None else None
        try:
            popen = proctree.popen(
                list(argv),
                stdout=f if f is not None else subprocess.DEVNULL,
                stderr=subprocess.STDOUT if f is not None else None,
                env=dict(self.env if env is None else env),
                cwd=self.cwd if cwd is None else cwd,
            )
        except BaseException:
            if f is not None:
                f.close()
            raise
        p = Proc(name, list(argv), popen, log, stop_signal, stop_timeout_s, f)
        self.procs.append(p)
        return p

    def rosmaster(
        self,
        port: int | None = None,
        log: Path | None = None,
        *,
        ready_s: float = ROSMASTER_READY_S,
        require_private_netns: bool = True,
    ) -> Proc:
        """Start Debian's rosmaster on `port` (default `free_port()`) as this stack's first
        process, wait until it answers (`ros1.wait_for_master`, at most `ready_s`), and point
        `self.env` at it (`child_env(ros_master_uri=...)`), so what starts after it joins it.
        `self.master_uri` is its URI. Raises RosmasterError: not in a private network
        namespace (unless `require_private_netns` is false), a process already started,
        rosmaster missing, exited early (a port in use) or not answering in time."""
        if require_private_netns and not netns.in_private_netns():
            raise RosmasterError(
                "a rosmaster is started only inside a private network namespace (unshare -n: "
                f"only lo); this one has {netns.interfaces()}"
            )
        if self.procs:
            raise RosmasterError(
                f"the rosmaster must be the stack's first process (started: "
                f"{[p.name for p in self.procs]}), so that it is stopped last"
            )
        if shutil.which(ROSMASTER, path=self.env.get("PATH")) is None:
            raise RosmasterError(f"no {ROSMASTER} on PATH: {ros1.install_hint()}")
        port = free_port() if port is None else port
        uri = ros1.master_uri(port)
        env = child_env(self.env, ros_distro=False, rust_log=None, ros_master_uri=uri)
        p = self.start(ROSMASTER, rosmaster_argv(port), log, env=env, stop_signal=signal.SIGINT)
        try:
            _wait_for_master(p, uri, ready_s)
        except BaseException:
            p.stop(timeout_s=2.0)
            self.procs.remove(p)
            raise
        self.env = child_env(self.env, ros_distro=False, rust_log=None, ros_master_uri=uri)
        self.master_uri = uri
        return p

    def node(self, argv: Sequence[str], log: Path | None, **kw: Any) -> Proc:
        """`start` named policy_node (`argv`: `node_argv(...)`)."""
        return self.start(NODE, argv, log, **kw)

    def bridge(self, argv: Sequence[str], log: Path | None, **kw: Any) -> Proc:
        """`start` named sim_bridge (`argv`: `bridge_argv(...)`)."""
        return self.start(BRIDGE, argv, log, **kw)

    def __getitem__(self, name: str) -> Proc:
        """The last process started under `name`."""
        for p in reversed(self.procs):
            if p.name == name:
                return p
        raise KeyError(name)

    def stop(self) -> dict[str, int]:
        """Stop every process, the last started first (`Proc.stop`: its signal, its grace, its
        tree); their exit statuses by name. Safe to call again."""
        rcs: dict[str, int] = {}
        for p in reversed(self.procs):
            rcs[p.name] = p.stop()
        return rcs

    def __enter__(self) -> Stack:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
