"""policy_node bounds what it logs and counts what it cannot decode (issue 15 items 3, 4).

Over DDS against Cyclone peers, inside a private network namespace (the outer test re-runs this
file with `--inner` under `unshare -n`, loopback only). The node runs in real time on the wall
clock, so `/policy/state` goes out on its timer whatever the node receives:
* a 1 MB string on /policy/operator is logged (stderr and /rosout) as a prefix and its length;
* messages that do not decode (a non-UTF-8 string on /policy/operator, a non-UTF-8 frame_id on
  /joint_states) are each counted in /policy/state (`counters.undecodable_msgs`) and warned
  about once per subscription.
The undecodable messages are written with look-alike types whose strings are byte sequences:
CDR lays a string out as a byte sequence with a NUL at the end, so the node sees a string whose
bytes are not UTF-8.
"""

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import _sil

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "weights" / "random_init"
BIG = 1 << 20


def test_node_bounds_logs_and_counts_undecodable_messages() -> None:
    assert POLICY.joinpath("policy.json").exists(), f"missing exported policy {POLICY}"
    _sil.build_debug_node()
    _sil.run_file_in_netns(__file__, "--inner", 43)


# ---------------------------------------------------------------------------------------------
# inner part: runs inside the namespace


def inner() -> int:
    sys.path.insert(0, str(ROOT / "sim_bridge"))
    os.environ.setdefault(
        "CYCLONEDDS_URI", (ROOT / "sim_bridge" / "sim_bridge" / "cyclone-loopback.xml").as_uri()
    )
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.annotations import final
    from cyclonedds.idl.types import float64, sequence, uint8
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    @final
    @dataclass
    class RawString(IdlStruct, typename="std_msgs::msg::dds_::String_"):
        data: sequence[uint8] = field(default_factory=list)

    @final
    @dataclass
    class RawHeader(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: msgs.Time = field(default_factory=msgs.Time)
        frame_id: sequence[uint8] = field(default_factory=list)

    @final
    @dataclass
    class RawJointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
        header: RawHeader = field(default_factory=RawHeader)
        name: sequence[str] = field(default_factory=list)
        position: sequence[float64] = field(default_factory=list)
        velocity: sequence[float64] = field(default_factory=list)
        effort: sequence[float64] = field(default_factory=list)

    domain = int(os.environ["ROS_DOMAIN_ID"])
    log_path = Path("/tmp/policy_node_bounds_test.log")
    node = _sil.debug_node(  # the node's default mode: real time
        log_path,
        POLICY,
        None,
        "state_rate_hz=20",
    )
    try:
        dp = dds.make_participant(domain)
        # the look-alike types go on a participant of their own (one type per topic name)
        dp_raw = dds.make_participant(domain)
        op_topic = dds.dds_topic_name("/policy/operator")
        w_op = DataWriter(dp, Topic(dp, op_topic, msgs.String), qos=dds.reliable_qos(depth=10))
        w_op_raw = DataWriter(
            dp_raw, Topic(dp_raw, op_topic, RawString), qos=dds.reliable_qos(depth=10)
        )
        w_js_raw = DataWriter(
            dp_raw,
            Topic(dp_raw, dds.dds_topic_name("/joint_states"), RawJointState),
            qos=dds.sensor_qos(depth=10),
        )
        r_state = dds.Reader(
            dp, Topic(dp, "rt/policy/state", msgs.String), dds.reliable_qos(depth=100)
        )
        r_log = dds.Reader(dp, Topic(dp, "rt/rosout", msgs.Log), dds.rosout_qos())
        logs: list = []

        def undecodable(timeout_s: float = 10.0, want: int | None = None) -> int:
            """The node's undecodable count from /policy/state (waits for `want`)."""
            t0, n = time.monotonic(), -1
            while time.monotonic() - t0 < timeout_s:
                assert node.poll() is None, "node exited"
                for s in r_state.take(0.1, max_samples=100):
                    n = json.loads(s.data)["counters"]["undecodable_msgs"]
                logs.extend(r_log.take(max_samples=500))
                if n >= 0 and (want is None or n >= want):
                    return n
            raise AssertionError(f"undecodable_msgs {n}, wanted {want}")

        t0 = time.monotonic()
        while not (
            r_state.matched_writers() and w_op.get_publication_matched_status().current_count
        ):
            assert time.monotonic() - t0 < 30, "the node never matched"
            time.sleep(0.05)
        time.sleep(0.5)
        assert undecodable() == 0

        # 1. a 1 MB operator request: logged as a prefix and its length
        w_op.write(msgs.String(data="x" * BIG))
        want = f'unknown operator request "{"x" * 64}…" ({BIG} bytes)'
        t0 = time.monotonic()
        while want not in log_path.read_text():
            assert time.monotonic() - t0 < 10, "the 1 MB request was not logged as expected"
            time.sleep(0.1)
        longest = max(len(line) for line in log_path.read_text().splitlines())
        assert longest < 1000, f"a log line of {longest} characters"
        t0 = time.monotonic()
        while not any(want in m.msg for m in logs):
            assert time.monotonic() - t0 < 10, "the 1 MB request is not on /rosout bounded"
            logs.extend(r_log.take(0.1, max_samples=500))
        assert max(len(m.msg) for m in logs) < 1000

        # 2. non-UTF-8 operator strings: counted, warned once
        for _ in range(3):
            w_op_raw.write(RawString(data=list(b"\xff\xfewalk\x00")))
        assert undecodable(want=3) == 3
        # 3. a JointState whose frame_id is not UTF-8 (a sensor subscription): the same
        for k in range(3):
            w_js_raw.write(
                RawJointState(
                    header=RawHeader(stamp=msgs.time_from_ns(10**9 + k), frame_id=[0xC3, 0x28, 0]),
                    name=["leg_left_1_joint"],
                    position=[0.0],
                    velocity=[0.0],
                    effort=[],
                )
            )
        assert undecodable(want=6) == 6
        time.sleep(0.3)
        text = log_path.read_text()
        for topic in ("/policy/operator", "/joint_states"):
            n = text.count(f"undecodable message on {topic}")
            assert n == 1, f"{n} warnings for {topic}:\n{text[-2000:]}"
        # a good message re-arms the warning, like the command refusals
        w_op.write(msgs.String(data="walk"))
        t0 = time.monotonic()
        while "operator request: Walk" not in log_path.read_text():
            assert time.monotonic() - t0 < 10, "walk not received"
            time.sleep(0.05)
        w_op_raw.write(RawString(data=list(b"\xff\x00")))
        assert undecodable(want=7) == 7
        time.sleep(0.3)
        n = log_path.read_text().count("undecodable message on /policy/operator")
        assert n == 2, f"{n} warnings after a good message"
        assert node.poll() is None, "node died"
        print(f"bounds ok: longest log line {longest}, undecodable counted 7")
        print("INNER OK")
        return 0
    finally:
        node.stop()  # SIGTERM, 5 s, then its tree
        print("---- node log (tail) ----")
        print(log_path.read_text()[-3000:])


if __name__ == "__main__" and "--inner" in sys.argv:
    sys.exit(inner())
