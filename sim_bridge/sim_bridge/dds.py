"""ROS 2 conventions on plain Cyclone DDS: network safety, names, QoS, graph, rosout.

Network safety (DESIGN §7): `configure_cyclone()` must run before the first DomainParticipant.
With no `CYCLONEDDS_URI` it points Cyclone at the loopback XML shipped in this package. A
user-supplied config is accepted only if every interface it names is loopback, unless
`ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET` says the user wants the real network.
"""

from __future__ import annotations

import functools
import logging
import os
import re
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, MutableMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
from cyclonedds.core import (
    InstanceState,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from sim_bridge import msgs

log = logging.getLogger("sim_bridge.dds")

LOOPBACK_XML: Path = Path(__file__).resolve().with_name("cyclone-loopback.xml")


class DdsConfigError(RuntimeError):
    """The DDS configuration would put traffic on a real network (or is unreadable)."""


# --------------------------------------------------------------------------------------------
# network safety


def _is_loopback_interface(el: ET.Element) -> bool:
    addr = (el.get("address") or "").strip()
    name = (el.get("name") or "").strip()
    if addr:
        return addr.startswith("127.") or addr in ("::1", "localhost")
    return name == "lo"


def _strip_ns(root: ET.Element) -> None:
    for el in root.iter():
        if isinstance(el.tag, str) and "}" in el.tag:
            el.tag = el.tag.split("}", 1)[1]


def _config_texts(uri: str) -> list[tuple[str, str]]:
    """(source, xml) for each part of a CYCLONEDDS_URI (comma-separated files / inline XML)."""
    if "<" in uri:  # inline XML (Cyclone also allows mixing; treat the whole text as XML)
        return [("inline", uri)]
    parts: list[tuple[str, str]] = []
    for raw in uri.split(","):
        part = raw.strip()
        if not part:
            continue
        path = unquote(urlparse(part).path) if part.startswith("file:") else part
        try:
            parts.append((path, Path(path).read_text()))
        except OSError as e:
            raise DdsConfigError(f"CYCLONEDDS_URI names {path!r}, which cannot be read: {e}") from e
    return parts


def check_loopback_config(uri: str) -> list[str]:
    """Raise DdsConfigError unless `uri` confines Cyclone to loopback. Returns warnings."""
    interfaces: list[ET.Element] = []
    legacy: list[str] = []
    warnings: list[str] = []
    multicast: list[str] = []
    peers = 0
    index = False
    for src, text in _config_texts(uri):
        body = text.strip()
        if body.startswith("<?xml"):
            body = body.split("?>", 1)[1].strip()
        if not body.startswith("<CycloneDDS"):
            body = f"<CycloneDDS>{body}</CycloneDDS>"
        try:
            root = ET.fromstring(body)
        except ET.ParseError as e:
            raise DdsConfigError(f"CYCLONEDDS_URI part {src!r} is not valid XML: {e}") from e
        _strip_ns(root)
        interfaces += root.findall(".//Interfaces/NetworkInterface")
        legacy += [el.text or "" for el in root.findall(".//NetworkInterfaceAddress")]
        multicast += [(el.text or "").strip().lower() for el in root.findall(".//AllowMulticast")]
        peers += len(root.findall(".//Peers/Peer"))
        index = index or any(
            (el.text or "").strip().lower() == "auto" for el in root.findall(".//ParticipantIndex")
        )
    if not interfaces and not legacy:
        raise DdsConfigError(
            f"CYCLONEDDS_URI={uri!r} names no network interface, so Cyclone would use the real "
            "network. Unset it to use the shipped loopback config, or set "
            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to allow the network explicitly."
        )
    bad = [
        ET.tostring(el, encoding="unicode").strip()
        for el in interfaces
        if not _is_loopback_interface(el)
    ]
    bad += [a for a in legacy if not (a.strip().startswith("127.") or a.strip() == "lo")]
    if bad:
        raise DdsConfigError(
            f"CYCLONEDDS_URI={uri!r} uses non-loopback interfaces {bad}; refusing to start. "
            "Set ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to allow the network explicitly."
        )
    if not multicast or multicast[-1] not in ("false", "0"):
        warnings.append("AllowMulticast is not false (harmless on loopback)")
    if not (peers and index):
        warnings.append(
            "config lacks Peers 127.0.0.1 and/or ParticipantIndex auto: RustDDS peers may fail "
            "to discover this process depending on start order (ros2_over_dds.md §3)"
        )
    return warnings


def configure_cyclone(env: MutableMapping[str, str] | None = None) -> str:
    """Set CYCLONEDDS_URI to the loopback config unless the user chose otherwise.

    Must run before the first DomainParticipant is created. Returns a one-line description.
    """
    env = os.environ if env is None else env
    rng = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper()
    uri = env.get("CYCLONEDDS_URI", "").strip()
    if rng == "SUBNET":
        shown = uri or "<Cyclone default>"
        return f"ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: network allowed, CYCLONEDDS_URI={shown}"
    if not uri:
        env["CYCLONEDDS_URI"] = LOOPBACK_XML.as_uri()
        return f"loopback only (shipped {LOOPBACK_XML})"
    for w in check_loopback_config(uri):
        log.warning("CYCLONEDDS_URI: %s", w)
    return f"loopback only (user config {uri})"


def domain_id_from_env(env: MutableMapping[str, str] | None = None) -> int:
    env = os.environ if env is None else env
    raw = env.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        d = int(raw)
    except ValueError as e:
        raise DdsConfigError(f"ROS_DOMAIN_ID={raw!r} is not an integer") from e
    if not 0 <= d <= 232:
        raise DdsConfigError(f"ROS_DOMAIN_ID={d} outside 0..232")
    return d


# --------------------------------------------------------------------------------------------
# names and QoS


def dds_topic_name(ros_name: str, namespace: str = "/") -> str:
    """ROS topic name -> DDS topic name: '/joint_states' -> 'rt/joint_states'.

    Relative names are resolved against `namespace`.
    """
    name = ros_name.strip()
    if not name.startswith("/"):
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        name = f"{ns}/{name}"
    if not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", name):
        raise ValueError(f"invalid ROS topic name {ros_name!r}")
    return "rt" + name


def _base(*policies: Any) -> Qos:
    return Qos(*policies, Policy.DataRepresentation(use_cdrv0_representation=True))


def sensor_qos(reliable: bool = False, depth: int = 1) -> Qos:
    """ROS 'sensor data': best effort, volatile, keep last."""
    rel = (
        Policy.Reliability.Reliable(duration(milliseconds=100))
        if reliable
        else Policy.Reliability.BestEffort
    )
    return _base(rel, Policy.Durability.Volatile, Policy.History.KeepLast(depth))


def reliable_qos(depth: int = 1) -> Qos:
    return _base(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
    )


def discovery_qos(depth: int = 1) -> Qos:
    return _base(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(depth),
    )


def rosout_qos() -> Qos:
    return _base(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1000),
    )


# RIHS01 type hashes of the message types, computed by rosbags into msgs/ (their one source)
_RIHS01 = Path(__file__).resolve().parents[2] / "msgs" / "msg_defs" / "rihs01.txt"


@functools.lru_cache(maxsize=1)
def type_hashes() -> dict[str, str]:
    """DDS type name (`pkg::msg::dds_::T_`) -> `RIHS01_<hex>`; empty where msgs/ is not beside
    the package (an install without the repository announces no hashes)."""
    if not _RIHS01.exists():
        return {}
    out = {}
    for line in _RIHS01.read_text().splitlines():
        name, h = line.split()
        pkg, _, typ = name.split("/")
        out[f"{pkg}::msg::dds_::{typ}_"] = h
    return out


def with_type_hash(qos: Qos, topic: Topic) -> Qos:
    """`qos` plus the USER_DATA a Jazzy RMW puts on every endpoint (`typehash=RIHS01_…;`), so
    rmw_cyclonedds does not warn once per endpoint it discovers from us."""
    h = type_hashes().get(topic.typename)
    if h is None:
        return qos
    return Qos(*qos, Policy.Userdata(f"typehash={h};".encode()))


def make_writer(dp: DomainParticipant, topic: Topic, qos: Qos) -> DataWriter:
    return DataWriter(dp, topic, qos=with_type_hash(qos, topic))


def make_participant(domain_id: int) -> DomainParticipant:
    """A participant announced the way rmw_cyclonedds does (user data 'enclave=/;')."""
    qos = Qos(Policy.Userdata(b"enclave=/;"))
    return DomainParticipant(domain_id, qos=qos)


def gid_of(entity: Any) -> msgs.Gid:
    return msgs.Gid(data=list(entity.guid.bytes[:16]))


# --------------------------------------------------------------------------------------------
# reading


class Reader:
    """A DataReader with a WaitSet; `take(timeout)` waits up to timeout for the first sample."""

    def __init__(self, dp: DomainParticipant, topic: Topic, qos: Qos) -> None:
        self.reader: DataReader = DataReader(dp, topic, qos=with_type_hash(qos, topic))
        self._cond = ReadCondition(
            self.reader, ViewState.Any | InstanceState.Any | SampleState.NotRead
        )
        self._ws = WaitSet(dp)
        self._ws.attach(self._cond)

    def take(self, timeout_s: float = 0.0, max_samples: int = 64) -> list[Any]:
        if timeout_s > 0.0:
            self._ws.wait(duration(microseconds=max(1, int(timeout_s * 1e6))))
        samples = self.reader.take(N=max_samples, condition=self._cond)
        # instance-state notifications (a writer went away) carry no data
        return [s for s in samples if not isinstance(s, InvalidSample)]

    def matched_writers(self) -> int:
        return int(self.reader.get_subscription_matched_status().current_count)


# --------------------------------------------------------------------------------------------
# ROS graph


class GraphAnnouncer:
    """Publishes this participant's node on `ros_discovery_info` (what `ros2 node list` reads)."""

    TOPIC = "ros_discovery_info"

    def __init__(self, dp: DomainParticipant, node_name: str, namespace: str = "/") -> None:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", node_name):
            raise ValueError(f"invalid ROS node name {node_name!r}")
        self.dp = dp
        self.node_name = node_name
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        topic = Topic(dp, self.TOPIC, msgs.ParticipantEntitiesInfo)
        self.writer = make_writer(dp, topic, discovery_qos())

    def announce(
        self, readers: Iterable[Any], writers: Iterable[Any]
    ) -> msgs.ParticipantEntitiesInfo:
        info = msgs.ParticipantEntitiesInfo(
            gid=gid_of(self.dp),
            node_entities_info_seq=[
                msgs.NodeEntitiesInfo(
                    node_namespace=self.namespace,
                    node_name=self.node_name,
                    reader_gid_seq=[gid_of(r) for r in readers],
                    writer_gid_seq=[gid_of(w) for w in writers],
                )
            ],
        )
        self.writer.write(info)
        return info


def graph_nodes(dp: DomainParticipant, wait_s: float = 1.0) -> dict[str, list[str]]:
    """Nodes announced on ros_discovery_info: participant gid hex -> ['/ns/name', ...]."""
    topic = Topic(dp, GraphAnnouncer.TOPIC, msgs.ParticipantEntitiesInfo)
    reader = DataReader(dp, topic, qos=discovery_qos(depth=50))
    out: dict[str, list[str]] = {}
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        for s in reader.take(N=64):
            if isinstance(s, InvalidSample):
                continue
            key = bytes(s.gid.data).hex()
            out[key] = [
                (n.node_namespace.rstrip("/") + "/" + n.node_name) for n in s.node_entities_info_seq
            ]
        time.sleep(0.05)
    return out


# --------------------------------------------------------------------------------------------
# rosout


class RosoutHandler(logging.Handler):
    """Forwards log records to /rosout (rcl_interfaces/Log) so ROS tools see them."""

    _LEVELS = (
        (logging.ERROR, msgs.LOG_ERROR),
        (logging.WARNING, msgs.LOG_WARN),
        (logging.INFO, msgs.LOG_INFO),
    )

    def __init__(self, dp: DomainParticipant, node_name: str, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.node_name = node_name
        topic = Topic(dp, "rt/rosout", msgs.Log)
        self.writer = make_writer(dp, topic, rosout_qos())

    def emit(self, record: logging.LogRecord) -> None:
        try:
            lvl = next((r for p, r in self._LEVELS if record.levelno >= p), msgs.LOG_DEBUG)
            self.writer.write(
                msgs.Log(
                    stamp=msgs.time_from_ns(time.time_ns()),
                    level=lvl,
                    name=self.node_name,
                    msg=record.getMessage(),
                    file=record.pathname,
                    function=record.funcName,
                    line=record.lineno,
                )
            )
        except Exception:  # logging must never raise
            self.handleError(record)


# --------------------------------------------------------------------------------------------
# discovery diagnostics


@dataclass(frozen=True)
class RemoteEndpoint:
    topic: str
    type_name: str
    reliable: bool
    participant: str


def remote_writers(dp: DomainParticipant, wait_s: float = 0.0) -> list[RemoteEndpoint]:
    """Every DDS writer this participant has discovered (its own excluded)."""
    reader = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    if wait_s > 0:  # the builtin cache is filled at once; waiting only catches late joiners
        time.sleep(wait_s)
    own = dp.guid
    out: list[RemoteEndpoint] = []
    for s in reader.read(N=1024):
        if s.participant_key == own:
            continue
        rel = s.qos[Policy.Reliability] if s.qos is not None else None
        out.append(
            RemoteEndpoint(
                topic=s.topic_name,
                type_name=s.type_name,
                reliable=isinstance(rel, Policy.Reliability.Reliable),
                participant=str(s.participant_key),
            )
        )
    return out


def diagnose_missing_writer(
    dp: DomainParticipant, topic: str, type_name: str, reader_reliable: bool, domain_id: int
) -> str:
    """A human explanation of why no writer matches our reader on `topic`."""
    writers = remote_writers(dp)
    lines = [
        f"no matched writer on {topic!r} (type {type_name}) in ROS_DOMAIN_ID={domain_id}, "
        f"CYCLONEDDS_URI={os.environ.get('CYCLONEDDS_URI', '<unset>')}."
    ]
    if not writers:
        lines.append(
            "No remote DDS writer was discovered at all: the peer is not running, uses another "
            "domain id, or is not pinned to loopback (RustDDS: with_only_networks([127.0.0.1]))."
        )
    same = [w for w in writers if w.topic == topic]
    for w in same:
        if w.type_name != type_name:
            lines.append(f"a writer on {topic} has type {w.type_name!r}, expected {type_name!r}")
        elif reader_reliable and not w.reliable:
            lines.append(f"a writer on {topic} is best effort but this reader is reliable")
        else:
            lines.append(f"a compatible writer on {topic} exists (participant {w.participant})")
    if writers and not same:
        topics = sorted({w.topic for w in writers})
        lines.append(f"remote writers exist on other topics: {topics} (topic name or namespace?)")
    return " ".join(lines)


# --------------------------------------------------------------------------------------------
# orderly shutdown


def delete_entities(entities: Iterable[Any]) -> None:
    """dds_delete each entity in the order given, and unregister it from cyclonedds-python so
    that its `Entity.__del__` never deletes it again (at interpreter shutdown, from GC)."""
    from cyclonedds.core import Entity

    for ent in entities:
        ref = getattr(ent, "_ref", None)
        if ref is None or Entity._entities.pop(ref, None) is None:
            continue  # not an entity, or already deleted
        ent._delete(ref)  # a ctypes call: releases the GIL while Cyclone works


def close_entities(entities: Iterable[Any], timeout_s: float = 3.0) -> bool:
    """Delete `entities` in order on a daemon thread; False if that did not finish in time.

    Why (issue 15.1): Cyclone's `dds_writer_close` hands the DDSI writer to its garbage-collector
    thread and waits on a condition variable, without a timeout, until that thread has torn it
    down. The teardown waits for every thread Cyclone knows to make progress, and the Python
    binding's type hooks (sertype free/compare) take the GIL from Cyclone's threads; left to
    `Entity.__del__` at interpreter shutdown, in whatever order GC picks, one stuck step is a
    hang forever. Here the order is explicit and the wait bounded. A caller that gets False
    should flush its output and leave with `os._exit`, leaving nothing for `Entity.__del__`.
    """
    ents = list(entities)
    done = threading.Event()

    def work() -> None:
        try:
            delete_entities(ents)
        finally:
            done.set()

    threading.Thread(target=work, name="dds-close", daemon=True).start()
    return done.wait(timeout_s)


def shutdown_order(
    dp: DomainParticipant, readers: Iterable[Reader], writers: Iterable[Any]
) -> list[Any]:
    """The participant's entities in deletion order: each reader's waitset, condition and
    reader, the writers, the topics and implicit publishers/subscribers they kept alive, then
    the participant itself."""
    readers = list(readers)
    rds = [r.reader for r in readers]
    first: list[Any] = [e for r in readers for e in (r._ws, r._cond, r.reader)]
    wrs = list(writers)
    kept = [
        k
        for e in (*rds, *wrs)
        for k in getattr(e, "_keepalive_entities", [])
        if k is not None and k is not dp
    ]
    out: list[Any] = []
    seen: set[int] = set()
    for e in (*first, *wrs, *kept, dp):
        if e._ref not in seen:
            seen.add(e._ref)
            out.append(e)
    return out
