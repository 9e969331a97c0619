"""Type hashes in DDS USER_DATA (issue 17 §7), read from the other side, inside `unshare -n`.

Since Iron, ROS 2's RMWs put `typehash=RIHS01_<hex>;` in every reader's and writer's USER_DATA
and warn once per discovered endpoint that lacks it. A Cyclone participant reads what the node
announces from the builtin publication and subscription topics:

* the mechanism: a Cyclone writer of ours with the USER_DATA a Jazzy RMW sends is read back
  exactly, so the check below can see a hash when there is one;
* the bridge (Cyclone, `Policy.Userdata`): every endpoint of a type msgs/ has a hash for carries
  the right one;
* the node: every endpoint's USER_DATA is either the right hash for its type (`msgs`' RIHS01
  table, computed by rosbags) or absent. Absent is today's state: RustDDS 0.15 cannot send
  USER_DATA (evidence in policy_node/README.md, "Type hashes on the wire"); the test prints how
  many endpoints lack it, and fails on a wrong or malformed one.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from reemc_tools import proctree, stack

import _sil

MODULE = "test_type_hash"


def _endpoints(dp, wait_s: float) -> list:
    from cyclonedds.builtin import (
        BuiltinDataReader,
        BuiltinTopicDcpsPublication,
        BuiltinTopicDcpsSubscription,
    )

    readers = [
        BuiltinDataReader(dp, BuiltinTopicDcpsPublication),
        BuiltinDataReader(dp, BuiltinTopicDcpsSubscription),
    ]
    time.sleep(wait_s)
    return [s for r in readers for s in r.read(N=4096)]


def _user_data(sample) -> bytes | None:
    from cyclonedds.qos import Policy

    q = sample.qos
    if q is None or Policy.Userdata not in q:
        return None
    return bytes(q[Policy.Userdata].data)


def inner_type_hashes_in_user_data() -> None:
    _sil.assert_netns()
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    dds.configure_cyclone()
    hashes = dds.type_hashes()  # msgs/msg_defs/rihs01.txt, parsed once by the bridge's code
    assert hashes, "msgs/msg_defs/rihs01.txt not found beside sim_bridge"
    domain = dds.domain_id_from_env()
    obs = DomainParticipant(domain)

    # The mechanism: what a Jazzy RMW would announce, read back by another participant.
    other = DomainParticipant(domain)
    want = f"typehash={hashes['sensor_msgs::msg::dds_::JointState_']};".encode()
    w = DataWriter(
        other,
        Topic(other, "rt/type_hash_probe", msgs.JointState),
        qos=Qos(Policy.Userdata(want)),
    )
    probe = [s for s in _endpoints(obs, 1.0) if s.topic_name == "rt/type_hash_probe"]
    assert probe and _user_data(probe[0]) == want, probe
    del w

    # The node.
    log = Path(tempfile.mkdtemp(prefix="policy_node_hash_")) / "node.log"
    node = _sil.NodeProc(  # ROS_DISTRO set, RUST_LOG as the caller's
        _sil.RANDOM_POLICY, "lockstep", log_path=log, env=stack.child_env(rust_log=None)
    )
    try:
        seen: dict[str, object] = {}
        end = time.monotonic() + 20
        while time.monotonic() < end and "rt/joint_commands" not in seen:
            for s in _endpoints(obs, 0.5):
                if str(s.participant_key) not in (str(obs.guid), str(other.guid)):
                    seen.setdefault(s.topic_name, s)
    finally:
        node.stop()
    node_keys = {str(s.participant_key) for s in seen.values()}
    ros = {t: s for t, s in seen.items() if t.startswith("rt/")}
    assert "rt/joint_commands" in ros and "rt/joint_states" in ros, (sorted(seen), log.read_text())
    lacking = []
    for topic, s in sorted(ros.items()):
        ud = _user_data(s)
        if not ud:
            lacking.append(topic)
            continue
        text = ud.decode()
        entries = dict(e.split("=", 1) for e in text.split(";") if e)
        assert s.type_name in hashes, (topic, s.type_name)
        assert entries.get("typehash") == hashes[s.type_name], (topic, text)
    print(
        f"ok type hashes: {len(ros) - len(lacking)} of {len(ros)} node endpoints carry the right "
        f"typehash; {len(lacking)} carry none (RustDDS cannot set USER_DATA): {lacking}"
    )

    # The bridge (Cyclone: Policy.Userdata): every endpoint of a type msgs/ knows carries it.
    bridge = _sil.Bridge("--lockstep", "--ticks", "1000000", "--policy", str(_sil.RANDOM_POLICY))
    try:
        seen = {}
        end = time.monotonic() + 20
        while time.monotonic() < end and "rt/joint_states" not in seen:
            for s in _endpoints(obs, 0.5):
                key = str(s.participant_key)
                if key not in (str(obs.guid), str(other.guid)) and key not in node_keys:
                    seen.setdefault(s.topic_name, s)
    finally:
        proctree.stop(bridge.proc, timeout_s=5.0)
    ros = {t: s for t, s in seen.items() if t.startswith("rt/") and s.type_name in hashes}
    assert "rt/joint_states" in ros and "rt/joint_commands" in ros, sorted(seen)
    for topic, s in sorted(ros.items()):
        ud = _user_data(s)
        assert ud is not None, (topic, "bridge endpoint without USER_DATA")
        entries = dict(e.split("=", 1) for e in ud.decode().split(";") if e)
        assert entries.get("typehash") == hashes[s.type_name], (topic, ud)
    print(f"ok bridge type hashes: all {len(ros)} bridge endpoints carry the right typehash")


def test_type_hashes_in_user_data_are_right_or_absent():
    out = _sil.run_in_netns("inner_type_hashes_in_user_data", 116, 120, MODULE)
    assert "ok type hashes" in out
    print(out.strip().splitlines()[-1])
