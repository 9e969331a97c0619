"""policy_node's optional real-time settings over DDS (issue 15, real time), in a private netns.

The node is started with `sched_fifo_priority`, `cpu_affinity` and `lock_memory`; each is
applied or, where this machine refuses, warned about and left out, and `/policy/state` says
which hold (`realtime`). A CPU this machine does not have is refused without stopping the node.
"""

import json
import os
import sys
import time
from pathlib import Path

import _sil

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "weights" / "random_init"


def test_node_applies_or_explains_its_realtime_settings() -> None:
    assert POLICY.joinpath("policy.json").exists(), f"missing exported policy {POLICY}"
    _sil.build_debug_node()
    _sil.run_file_in_netns(__file__, "--inner", 44)


def _state_and_log(params: list[str], log_path: Path) -> tuple[dict, str]:
    """Start the node with `params`, return its first /policy/state and its log."""
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    node = _sil.debug_node(  # the node's default mode: real time
        log_path,
        POLICY,
        None,
        "state_rate_hz=20",
        *params,
    )
    try:
        dp = dds.make_participant(int(os.environ["ROS_DOMAIN_ID"]))
        r_state = dds.Reader(
            dp, Topic(dp, "rt/policy/state", msgs.String), dds.reliable_qos(depth=10)
        )
        t0 = time.monotonic()
        while True:
            assert time.monotonic() - t0 < 30, "no /policy/state"
            assert node.poll() is None, f"node exited:\n{log_path.read_text()[-2000:]}"
            got = r_state.take(0.1)
            if got:
                return json.loads(got[-1].data), log_path.read_text()
    finally:
        node.stop()  # SIGTERM, 5 s, then its tree


def inner() -> int:
    sys.path.insert(0, str(ROOT / "sim_bridge"))
    os.environ.setdefault(
        "CYCLONEDDS_URI", (ROOT / "sim_bridge" / "sim_bridge" / "cyclone-loopback.xml").as_uri()
    )
    log_path = Path("/tmp/policy_node_rt_settings_test.log")

    # defaults: nothing asked, nothing in force
    state, log = _state_and_log([], log_path)
    assert state["realtime"] == {
        "sched_fifo_priority": None,
        "cpu_affinity": None,
        "memory_locked": False,
        "refused": [],
    }, state["realtime"]
    assert "real-time settings in force for the control loop: none" in log

    # all three: each holds or is refused with its reason (this machine decides which)
    state, log = _state_and_log(
        ["sched_fifo_priority=10", "cpu_affinity=[0]", "lock_memory=true"], log_path
    )
    rt = state["realtime"]
    refused = {r.split(":")[0] for r in rt["refused"]}
    assert (rt["sched_fifo_priority"] == 10) != ("sched_fifo_priority" in refused), rt
    assert (rt["cpu_affinity"] == [0]) != ("cpu_affinity" in refused), rt
    assert rt["memory_locked"] != ("lock_memory" in refused), rt
    for what in refused:
        assert f"real-time setting {what} not applied, running without it" in log, log
    print(f"this machine: {rt}")

    # a CPU that does not exist: refused, the node runs on
    state, log = _state_and_log(["cpu_affinity=[1023]"], log_path)
    assert state["realtime"]["cpu_affinity"] is None
    assert state["realtime"]["refused"][0].startswith("cpu_affinity: "), state["realtime"]
    assert "real-time setting cpu_affinity not applied" in log
    print("INNER OK")
    return 0


if __name__ == "__main__" and "--inner" in sys.argv:
    sys.exit(inner())
