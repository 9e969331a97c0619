"""reemc_tools.stack: the node's command line and environment, and stopping what it started."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from reemc_tools import proctree, stack


def test_node_argv_puts_each_option_in_its_place():
    argv = stack.node_argv(
        Path("weights/p"),
        "realtime",
        ["a=1", "b=2"],
        flags=["--use-sim-time"],
        ros_args=["--ros-args", "-p", "c:=3"],
        binary="/bin/node",
    )
    assert argv == [
        "/bin/node",
        "--policy-dir",
        "weights/p",
        "--mode",
        "realtime",
        "--use-sim-time",
        "-p",
        "a=1",
        "-p",
        "b=2",
        "--ros-args",
        "-p",
        "c:=3",
    ]
    # no policy, no mode: the node's parameters decide (a params file, its default mode)
    assert stack.node_argv(None, None, ["x=1"], binary="n") == ["n", "-p", "x=1"]
    assert stack.node_argv("p", binary="n") == ["n", "--policy-dir", "p", "--mode", "lockstep"]


def test_bridge_argv_runs_the_module_with_this_interpreter():
    assert stack.bridge_argv("--lockstep") == [sys.executable, "-m", "sim_bridge.cli", "--lockstep"]
    assert stack.bridge_argv("x", module="fake")[1:] == ["-m", "fake", "x"]


def test_node_binary_prefers_the_environment_then_release_then_debug(tmp_path, monkeypatch):
    monkeypatch.setattr(stack, "ROOT", tmp_path)
    monkeypatch.delenv("POLICY_NODE_BIN", raising=False)
    with pytest.raises(FileNotFoundError, match="not built"):
        stack.node_binary()
    debug = tmp_path / "target" / "debug" / "policy_node"
    release = tmp_path / "target" / "release" / "policy_node"
    for p in (debug, release):
        p.parent.mkdir(parents=True)
    debug.touch()
    assert stack.node_binary() == debug
    release.touch()
    assert stack.node_binary() == release
    own = tmp_path / "own_node"
    monkeypatch.setenv("POLICY_NODE_BIN", str(own))
    assert stack.node_binary() == release  # named but missing: not taken
    own.touch()
    assert stack.node_binary() == own


def test_child_env_sets_the_distro_and_the_log_filter_as_asked():
    base = {"RUST_LOG": "debug", "KEEP": "1"}
    env = stack.child_env(base)
    assert env == {"RUST_LOG": "debug", "KEEP": "1", "ROS_DISTRO": "jazzy"}
    assert stack.child_env({"KEEP": "1"})["RUST_LOG"] == stack.RUST_LOG
    forced = stack.child_env(base, rust_log="force")
    assert forced["RUST_LOG"] == "info,rustdds=error,ros2_client=warn"
    assert stack.child_env(base, ros_distro=False, rust_log=None) == base
    assert "RUST_LOG" not in stack.child_env({}, rust_log=None)
    assert base == {"RUST_LOG": "debug", "KEEP": "1"}  # not changed


def _wait_for(path: Path, timeout_s: float = 10.0) -> str:
    end = time.monotonic() + timeout_s
    while not (path.exists() and path.read_text().strip()):
        assert time.monotonic() < end, f"{path} never written"
        time.sleep(0.02)
    return path.read_text().strip()


def test_stop_ends_the_processes_last_first_with_their_signals(tmp_path):
    order = tmp_path / "order"
    procs = stack.Stack(env={"PATH": "/usr/bin:/bin", "WHO": "x"}, cwd=tmp_path)

    def looper(name: str, sig: str) -> list[str]:
        # says it is ready, appends its name and the stack's env to `order` when `sig` arrives
        script = (
            f"trap 'echo \"{name} $WHO\" >> order; exit 0' {sig}; "
            f"echo {name} up; echo ok > {name}.ready; "
            "while :; do sleep 0.02; done"
        )
        return ["bash", "-c", script]

    # each is asked as it was started: `first` answers INT only, `second` TERM (the default)
    first = procs.start(
        "first", looper("first", "INT"), tmp_path / "first.log", stop_signal=signal.SIGINT
    )
    second = procs.start(
        "second", looper("second", "TERM"), tmp_path / "second.log", stop_timeout_s=5.0
    )
    second_again = procs.start("second", ["sleep", "30"], None, stop_signal=signal.SIGKILL)
    for n in ("first", "second"):
        _wait_for(tmp_path / f"{n}.ready")
    assert procs["second"] is second_again
    rcs = procs.stop()
    assert order.read_text().splitlines() == ["second x", "first x"]
    # by name; a name started twice: the earlier one's status (it stopped after the later)
    assert rcs == {"second": 0, "first": 0}
    assert first.returncode == 0
    assert second_again.returncode == -signal.SIGKILL
    assert (tmp_path / "first.log").read_text() == "first up\n"
    assert second.log() == "second up\n"
    assert procs.stop() == rcs  # again: nothing left to end, the same statuses


def test_stop_ends_the_whole_tree_of_a_process_that_ignores_its_signal(tmp_path):
    procs = stack.Stack(cwd=tmp_path)
    # ignores SIGTERM; its child runs in a session of its own (no process group reaches it)
    script = "trap '' TERM; setsid sleep 300 & echo $! > child.pid; while :; do sleep 0.05; done"
    p = procs.start("stubborn", ["bash", "-c", script], tmp_path / "log", stop_timeout_s=0.5)
    child = int(_wait_for(tmp_path / "child.pid"))
    assert proctree.alive([p.pid, child]) == [p.pid, child]
    t0 = time.monotonic()
    rc = procs.stop()["stubborn"]
    assert rc == -signal.SIGKILL  # TERM was ignored: ended after its 0.5 s grace
    end = time.monotonic() + 5.0
    while proctree.alive([child]) and time.monotonic() < end:
        time.sleep(0.05)
    assert proctree.alive([p.pid, child]) == [], "a process of the tree outlived stop()"
    assert time.monotonic() - t0 < 10.0


# --------------------------------------------------------------------------------------------
# ROS 1: the rosmaster as the stack's first process (issue 32). Offline: a stand-in `rosmaster`
# (a plain XML-RPC server on 127.0.0.1, no ROS) plays the master; the real one is started in a
# private network namespace by tests/test_bridge_ros1.py.

FAKE_MASTER = """#!{python}
import sys
from xmlrpc.server import SimpleXMLRPCServer
assert sys.argv[1:3] == ["--core", "-p"], sys.argv
server = SimpleXMLRPCServer(("127.0.0.1", int(sys.argv[3])), logRequests=False)
server.register_function(lambda caller: [1, "current system state", [[], [], []]],
                         "getSystemState")
print("fake master up", flush=True)
server.serve_forever()
"""


def _fake_rosmaster(bin_dir: Path, body: str) -> dict[str, str]:
    bin_dir.mkdir()
    exe = bin_dir / "rosmaster"
    exe.write_text(body.format(python=sys.executable))
    exe.chmod(0o755)
    return {"PATH": f"{bin_dir}:/usr/bin:/bin", "ROS_HOSTNAME": "robot.lab", "KEEP": "1"}


def test_child_env_points_ros1_at_a_master_on_loopback():
    base = {"ROS_HOSTNAME": "robot.lab", "ROS_IP": "10.0.0.2", "KEEP": "1"}
    env = stack.child_env(base, ros_master_uri="http://127.0.0.1:5000", ros_log_dir="/tmp/l")
    assert env["ROS_MASTER_URI"] == "http://127.0.0.1:5000"
    assert env["ROS_IP"] == "127.0.0.1"
    assert "ROS_HOSTNAME" not in env  # it would win over ROS_IP
    assert env["ROS_LOG_DIR"] == "/tmp/l"
    assert env["KEEP"] == "1"
    assert "ROS_MASTER_URI" not in stack.child_env({})  # ROS 1 only when asked
    assert stack.rosmaster_argv(5000) == ["rosmaster", "--core", "-p", "5000"]


def test_rosmaster_is_refused_outside_a_private_network_namespace(monkeypatch, tmp_path):
    monkeypatch.setattr(stack.netns, "in_private_netns", lambda: False)
    procs = stack.Stack(env=_fake_rosmaster(tmp_path / "bin", FAKE_MASTER))
    with pytest.raises(stack.RosmasterError, match="private network namespace"):
        procs.rosmaster()
    assert procs.procs == []  # nothing started


def test_rosmaster_starts_first_waits_until_it_answers_and_is_stopped_last(monkeypatch, tmp_path):
    monkeypatch.setattr(stack.netns, "in_private_netns", lambda: True)
    procs = stack.Stack(env=_fake_rosmaster(tmp_path / "bin", FAKE_MASTER), cwd=tmp_path)
    with procs:
        port = stack.free_port()
        master = procs.rosmaster(port, tmp_path / "master.log", ready_s=20.0)
        assert procs.master_uri == f"http://127.0.0.1:{port}"
        # it answers now (the wait returned after its first answer)
        assert stack.ros1.master_call(procs.master_uri, "getSystemState") == [[], [], []]
        # what starts next joins it, on loopback
        assert procs.env["ROS_MASTER_URI"] == procs.master_uri
        assert procs.env["ROS_IP"] == "127.0.0.1"
        assert "ROS_HOSTNAME" not in procs.env
        procs.start("after", ["sleep", "30"], None)
        with pytest.raises(stack.RosmasterError, match="first process"):
            procs.rosmaster()
        rcs = procs.stop()
    assert list(rcs) == ["after", "rosmaster"]  # stopped last
    assert master.returncode is not None
    assert "fake master up" in (tmp_path / "master.log").read_text()


def test_rosmaster_that_exits_early_is_reported_with_its_log(monkeypatch, tmp_path):
    monkeypatch.setattr(stack.netns, "in_private_netns", lambda: True)
    body = "#!/bin/sh\necho 'port in use' >&2\nexit 3\n"
    procs = stack.Stack(env=_fake_rosmaster(tmp_path / "bin", body), cwd=tmp_path)
    t0 = time.monotonic()
    with pytest.raises(stack.RosmasterError, match=r"exited 3 before answering:\n.*port in use"):
        procs.rosmaster(log=tmp_path / "master.log", ready_s=20.0)
    assert time.monotonic() - t0 < 10.0  # did not wait the whole bound
    assert procs.procs == []


def test_wait_for_master_is_bounded_and_names_the_uri():
    uri = stack.ros1.master_uri(stack.free_port())  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match=f"ROS_MASTER_URI={uri}"):
        stack.ros1.wait_for_master(uri, timeout_s=0.3)
    assert time.monotonic() - t0 < 3.0
