"""rosbag2 MCAP record and play without a ROS installation.

A bag is a rosbag2 *directory*: `metadata.yaml` plus one `.mcap` file (profile `ros2`, one
`ros2msg` schema per type with its nested definitions, CDR message encoding, channel metadata
`offered_qos_profiles`), written and read with `rosbags` 0.11.9 — the files `ros2 bag`, rosbags
and Foxglove open. Message payloads are exactly the DDS payloads (CDR little-endian with the
4-byte encapsulation header), produced and decoded by the Cyclone twins in `sim_bridge.msgs`.

`reemc-bag record [-o DIR] [TOPIC ...]` and `reemc-bag play DIR [--rate R] [--loop]
[--topics ...] [--remap FROM:=TO]`. Both apply the loopback DDS config first.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cyclonedds._clayer import ddspy_take as _ddspy_take  # raw CDR take (pinned 11.0.1)
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sim_bridge import msgs

from reemc_tools.topics import DEFAULT_RECORD, KNOWN_TOPICS, TopicSpec, ros_type_of_dds

log = logging.getLogger("reemc_bag")

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_ZERO = QosTime(0, 0)


def offered_qos(spec: TopicSpec, depth: int = 1) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.BEST_EFFORT if spec.sensor else QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if spec.transient_local else QosDurability.VOLATILE,
        _ZERO,
        _ZERO,
        QosLiveliness.AUTOMATIC,
        _ZERO,
        False,
    )


# ---------------------------------------------------------------------------------------------
# files (no DDS)


class BagWriter:
    """A rosbag2 MCAP bag directory being written. Thread-safe `write`."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag {self.path} exists")
        self._w = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._w.open()
        self._conns: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self._closed = False

    def add_topic(self, spec: TopicSpec, name: str | None = None) -> None:
        topic = name or spec.name
        with self._lock:
            if topic in self._conns:
                return
            self._conns[topic] = self._w.add_connection(
                topic,
                spec.ros_type,
                typestore=_TYPESTORE,
                offered_qos_profiles=[offered_qos(spec)],
            )
            self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, cdr: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            self._w.write(self._conns[topic], int(t_ns), cdr)
            self.counts[topic] += 1

    def write_msg(self, topic: str, t_ns: int, msg: Any) -> None:
        self.write(topic, t_ns, msg.serialize())

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._w.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class BagMessage:
    topic: str
    ros_type: str
    t_ns: int  # log time
    cdr: bytes

    def decode(self) -> Any:
        """The Cyclone twin of the message (known types only)."""
        return msgs.ROS_TYPES[self.ros_type].deserialize(self.cdr)


def bag_topics(path: Path | str) -> dict[str, str]:
    with AnyReader([Path(path)]) as r:
        return {c.topic: c.msgtype for c in r.connections}


def read_bag(path: Path | str, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Messages in log-time order (a bag directory or a bare .mcap)."""
    wanted = set(topics) if topics is not None else None
    with AnyReader([Path(path)]) as r:
        conns = [c for c in r.connections if wanted is None or c.topic in wanted]
        for c, t, raw in r.messages(connections=conns):
            yield BagMessage(c.topic, c.msgtype, int(t), bytes(raw))


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    out = {}
    for it in items:
        a, sep, b = it.partition(":=")
        if not sep or not a.startswith("/") or not b.startswith("/"):
            raise ValueError(f"remap {it!r}: expected /from:=/to")
        out[a] = b
    return out


def schedule(messages: Sequence[BagMessage], rate: float) -> list[tuple[float, BagMessage]]:
    """(offset in wall seconds from the start, message) honouring the original timing."""
    if rate <= 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    if not messages:
        return []
    t0 = messages[0].t_ns
    return [((m.t_ns - t0) / 1e9 / rate, m) for m in messages]


# ---------------------------------------------------------------------------------------------
# DDS


def _participant() -> Any:
    from sim_bridge import dds

    dds.configure_cyclone()
    return dds.make_participant(dds.domain_id_from_env())


def recorder_cyclone_config(out_dir: Path, rcvbuf: str = "4MB") -> str | None:
    """A CYCLONEDDS_URI for a recording process: the shipped loopback recipe plus a larger
    socket receive buffer (a Python recorder must not lose best-effort samples while a lockstep
    run streams at hundreds of ticks per second). None when the user chose their own config."""
    from sim_bridge import dds

    if (
        os.environ.get("CYCLONEDDS_URI")
        or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper() == "SUBNET"
    ):
        return None
    xml = dds.LOOPBACK_XML.read_text()
    extra = f'<Internal><SocketReceiveBufferSize min="{rcvbuf}"/></Internal>'
    xml = xml.replace("</Domain>", f"  {extra}\n  </Domain>", 1)
    path = Path(out_dir) / "cyclone-recorder.xml"
    path.write_text(xml)
    return path.as_uri()


def use_recorder_cyclone_config(out_dir: Path) -> str | None:
    """Point this process's CYCLONEDDS_URI at `recorder_cyclone_config(out_dir)` (call it before
    the first participant: Cyclone reads the config once per process). Returns the URI, None
    where the user's own config stands."""
    uri = recorder_cyclone_config(out_dir)
    if uri is not None:
        os.environ["CYCLONEDDS_URI"] = uri
    return uri


def resolve_specs(dp: Any, topics: Sequence[str], wait_s: float = 1.0) -> dict[str, TopicSpec]:
    """Topic names -> specs: the project's table, else the type a discovered writer offers."""
    from sim_bridge import dds

    out: dict[str, TopicSpec] = {}
    unknown = [t for t in topics if t not in KNOWN_TOPICS]
    found: dict[str, str] = {}
    if unknown:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and len(found) < len(unknown):
            for w in dds.remote_writers(dp, wait_s=0.2):
                ros = ros_type_of_dds(w.type_name)
                if w.topic.startswith("rt/") and ros:
                    found[w.topic[2:]] = ros
    for t in topics:
        if t in KNOWN_TOPICS:
            out[t] = KNOWN_TOPICS[t]
        elif t in found:
            out[t] = TopicSpec(t, found[t], sensor=False)
        else:
            log.warning("%s: unknown topic and no writer seen; not recorded", t)
    return out


class Recorder:
    """Records DDS topics into a BagWriter. Log times are the DDS source timestamps (when the
    publisher wrote, host clock), so a replay keeps the original order across topics.

    A thread of its own takes the samples, never a DDS listener: a Python listener runs on
    Cyclone's receive thread and needs the GIL there, so whenever this process is busy (an
    observer deserialising, a loaded host) the receive thread stalls, the socket overflows and
    every best-effort sample behind it is lost (a lockstep run on a loaded host kept 37 of 250
    /joint_states). Taken from a thread, the samples wait in the readers' deep histories, in C,
    and a slow recorder lags instead of dropping."""

    def __init__(
        self,
        dp: Any,
        bag: BagWriter,
        specs: Iterable[TopicSpec],
        on_message: Callable[[str, Any, int], None] | None = None,
    ) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from sim_bridge import dds

        self.bag = bag
        self._readers: list[tuple[str, type, Any]] = []
        self._by_name: dict[str, Any] = {}
        self._on_message = on_message
        self.last_arrival = time.monotonic()
        self._ws = WaitSet(dp)
        self._conds: list[Any] = []
        for spec in specs:
            bag.add_topic(spec)
            # best effort matches every writer; a deep history so a slow recorder lags, not drops
            qos = dds.sensor_qos(depth=100_000)
            if spec.transient_local:
                qos = dds.rosout_qos()
            topic = Topic(dp, dds.dds_topic_name(spec.name), spec.twin)
            r = DataReader(dp, topic, qos=qos)
            cond = ReadCondition(r, ViewState.Any | InstanceState.Any | SampleState.Any)
            self._ws.attach(cond)
            self._conds.append(cond)
            self._readers.append((spec.name, spec.twin, r))
            self._by_name[spec.name] = r
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self._take_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bag-recorder", daemon=True)
        self._thread.start()

    def wait_matched(self, names: Iterable[str], timeout_s: float) -> bool:
        """Wait until each named topic's reader has matched a writer (discovery done)."""
        want = [self._by_name[n] for n in names]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(r.get_subscription_matched_status().current_count > 0 for r in want):
                return True
            time.sleep(0.02)
        return False

    def _run(self) -> None:
        from cyclonedds.util import duration

        while not self._stop.is_set():
            self._ws.wait(duration(milliseconds=50))  # in C, GIL released
            self._take_all()

    def _take_all(self) -> int:
        """Take every sample waiting in every reader (raw CDR: no Python decode/encode round
        trip; decode only when a callback wants the message). Returns how many were written."""
        n = 0
        with self._take_lock:
            for name, twin, reader in self._readers:
                while True:
                    ret = _ddspy_take(reader._ref, self._mask, 256)
                    if isinstance(ret, int) or not ret:
                        break
                    now = time.time_ns()
                    self.last_arrival = time.monotonic()
                    for data, info in ret:
                        if not info.valid_data:
                            continue
                        # log time = the writer's source timestamp (same host clock): the
                        # original order and spacing across topics when taken in batches
                        t = int(info.source_timestamp) if info.source_timestamp > 0 else now
                        self.bag.write(name, t, bytes(data))
                        n += 1
                        if self._on_message is not None:
                            self._on_message(name, twin.deserialize(data), t)
                    if len(ret) < 256:
                        break
        return n

    def wait_idle(self, idle_s: float = 0.5, max_s: float = 30.0) -> None:
        """Wait until nothing arrived for idle_s (the recorder caught up), at most max_s."""
        end = time.monotonic() + max_s
        while time.monotonic() < end and time.monotonic() - self.last_arrival < idle_s:
            time.sleep(0.05)

    def close(self) -> None:
        """Stop the taking thread, write what is still waiting in the readers, close the bag."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._take_all()
        for cond in self._conds:
            self._ws.detach(cond)
        self._conds.clear()
        self._readers.clear()
        self.bag.close()


class Player:
    """Publishes a bag's messages with their original spacing / rate."""

    def __init__(
        self,
        dp: Any,
        messages: Sequence[BagMessage],
        remap: dict[str, str] | None = None,
        depth: int = 100,
        answer_topic: str | None = None,
        sync_topics: Sequence[str] = ("/joint_states", "/imu/data"),
        answer_timeout_s: float = 1.0,
    ) -> None:
        """`answer_topic` (e.g. /joint_commands): lockstep replay — once a header stamp has been
        published on every `sync_topics` topic in the bag, wait (up to answer_timeout_s) for a
        message on answer_topic with that stamp before going on (a lockstep node answers each
        sensor stamp once and skips stamps that arrive in a burst)."""
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic
        from sim_bridge import dds

        remap = remap or {}
        self.messages = [m for m in messages if m.ros_type in msgs.ROS_TYPES]
        skipped = {m.topic for m in messages if m.ros_type not in msgs.ROS_TYPES}
        for t in sorted(skipped):
            log.warning("%s: type has no Cyclone twin; skipped", t)
        self._writers: dict[str, Any] = {}
        self._decoded: list[Any] = [
            msgs.ROS_TYPES[m.ros_type].deserialize(m.cdr) for m in self.messages
        ]
        for m in self.messages:
            if m.topic in self._writers:
                continue
            spec = KNOWN_TOPICS.get(m.topic, TopicSpec(m.topic, m.ros_type, sensor=False))
            qos = dds.sensor_qos(depth=depth) if spec.sensor else dds.reliable_qos(depth)
            out = remap.get(m.topic, m.topic)
            typ = msgs.ROS_TYPES[m.ros_type]
            self._writers[m.topic] = DataWriter(
                dp, Topic(dp, dds.dds_topic_name(out), typ), qos=qos
            )
        self.published = 0
        self.answered = 0
        self.unanswered: list[int] = []
        self._answer: Any = None
        self._answers: set[int] = set()
        self.answer_timeout_s = answer_timeout_s
        present = {m.topic for m in self.messages}
        self._sync = [t for t in sync_topics if t in present]
        if answer_topic is not None and self._sync:
            self._answer = dds.Reader(
                dp,
                Topic(dp, dds.dds_topic_name(answer_topic), msgs.JointState),
                dds.reliable_qos(1000),
            )
        self._pending: dict[int, set[str]] = {}

    def _wait_answer(self, stamp: int, stop: threading.Event) -> None:
        end = time.monotonic() + self.answer_timeout_s
        while stamp not in self._answers and time.monotonic() < end and not stop.is_set():
            for m in self._answer.take(0.005, 1000):
                self._answers.add(msgs.ns_from_time(m.header.stamp))
        if stamp in self._answers:
            self.answered += 1
        else:
            self.unanswered.append(stamp)
            log.warning("no answer for stamp %d ns within %.2f s", stamp, self.answer_timeout_s)

    def _after_publish(self, topic: str, msg: Any, stop: threading.Event) -> None:
        if self._answer is None or topic not in self._sync:
            return
        stamp = msgs.ns_from_time(msg.header.stamp)
        seen = self._pending.setdefault(stamp, set())
        seen.add(topic)
        if len(seen) == len(self._sync):
            del self._pending[stamp]
            self._wait_answer(stamp, stop)

    def wait_for_readers(self, timeout_s: float, topics: Iterable[str] | None = None) -> bool:
        want = list(topics) if topics is not None else list(self._writers)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(
                self._writers[t].get_publication_matched_status().current_count > 0
                for t in want
                if t in self._writers
            ):
                return True
            time.sleep(0.05)
        return False

    def play(
        self,
        rate: float = 1.0,
        loop: bool = False,
        stop: threading.Event | None = None,
        between: Callable[[], None] | None = None,
    ) -> int:
        """Publish every message at its time / rate; returns how many were published."""
        plan = schedule(self.messages, rate)
        stop = stop or threading.Event()
        while not stop.is_set():
            start = time.monotonic()
            for (off, m), msg in zip(plan, self._decoded, strict=True):
                while not stop.is_set():
                    wait = start + off - time.monotonic()
                    if wait <= 0:
                        break
                    if between is not None:
                        between()
                    time.sleep(min(wait, 0.01))
                if stop.is_set():
                    break
                self._writers[m.topic].write(msg)
                self.published += 1
                t_before = time.monotonic()
                self._after_publish(m.topic, msg, stop)
                start += time.monotonic() - t_before  # waiting shifts the rest of the plan
            if not loop:
                break
        return self.published


# ---------------------------------------------------------------------------------------------
# CLI


def _cmd_record(a: argparse.Namespace) -> int:
    topics = a.topics or DEFAULT_RECORD
    out = Path(a.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    # a larger socket receive buffer, as preflight's and the demo's recorders (the config file
    # goes to a temporary folder: the bag directory must not exist yet)
    use_recorder_cyclone_config(Path(tempfile.mkdtemp(prefix="reemc-bag-")))
    dp = _participant()
    specs = resolve_specs(dp, topics)
    bag = BagWriter(out)
    rec = Recorder(dp, bag, specs.values())
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"recording {len(specs)} topics into {out} (Ctrl-C to stop)", file=sys.stderr)
    t_end = time.monotonic() + a.duration if a.duration else None
    while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
        stop.wait(0.1)
    rec.close()
    for t, n in sorted(bag.counts.items()):
        print(f"  {t}: {n}", file=sys.stderr)
    return 0


def _cmd_play(a: argparse.Namespace) -> int:
    messages = list(read_bag(a.bag, a.topics or None))
    if not messages:
        print(f"{a.bag}: no messages on the selected topics", file=sys.stderr)
        return 1
    dp = _participant()
    player = Player(dp, messages, parse_remaps(a.remap), answer_topic=a.lockstep or None)
    if a.wait_for_readers > 0 and not player.wait_for_readers(a.wait_for_readers):
        print("warning: not every topic has a reader yet; playing anyway", file=sys.stderr)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    n = player.play(rate=a.rate, loop=a.loop, stop=stop)
    time.sleep(0.2)  # let reliable writers deliver the tail
    print(f"published {n} messages", file=sys.stderr)
    if a.lockstep:
        print(f"answered {player.answered}, unanswered {len(player.unanswered)}", file=sys.stderr)
    return 0


def _cmd_info(a: argparse.Namespace) -> int:
    counts: dict[str, int] = {}
    types = bag_topics(a.bag)
    first = last = None
    for m in read_bag(a.bag):
        counts[m.topic] = counts.get(m.topic, 0) + 1
        first = m.t_ns if first is None else first
        last = m.t_ns
    dur = (last - first) / 1e9 if first is not None and last is not None else 0.0
    print(f"{a.bag}: {sum(counts.values())} messages, {dur:.3f} s")
    for t in sorted(types):
        print(f"  {t:40s} {types[t]:40s} {counts.get(t, 0)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bag", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record topics into a rosbag2 MCAP directory")
    r.add_argument("topics", nargs="*", help=f"default: {' '.join(DEFAULT_RECORD)}")
    r.add_argument("-o", "--output", help="bag directory (must not exist)")
    r.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    r.set_defaults(fn=_cmd_record)
    q = sub.add_parser("play", help="publish a bag's messages with their original timing")
    q.add_argument("bag", help="bag directory or .mcap file")
    q.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    q.add_argument("--loop", action="store_true")
    q.add_argument("--topics", nargs="*", default=[], help="only these topics")
    q.add_argument("--remap", action="append", default=[], metavar="FROM:=TO")
    q.add_argument(
        "--wait-for-readers",
        type=float,
        default=2.0,
        metavar="S",
        help="wait up to S for a reader on every topic before playing",
    )
    q.add_argument(
        "--lockstep",
        metavar="ANSWER_TOPIC",
        default="",
        help="after each /joint_states+/imu/data stamp wait for ANSWER_TOPIC (e.g. "
        "/joint_commands) with that stamp: replay sensors into a lockstep node",
    )
    q.set_defaults(fn=_cmd_play)
    i = sub.add_parser("info", help="topics, types and counts")
    i.add_argument("bag")
    i.set_defaults(fn=_cmd_info)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    a = build_parser().parse_args(argv)
    return int(a.fn(a))


if __name__ == "__main__":
    sys.exit(main())
