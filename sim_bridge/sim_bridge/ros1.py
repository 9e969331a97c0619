"""Debian's ROS 1 from the project's venv: rospy, genpy, rosbag, the message classes (issue 32).

Debian (bookworm) packages ROS 1 (ros_comm 1.15, the TCPROS of Kinetic and Melodic) for its own
Python 3.11 in `/usr/lib/python3/dist-packages`, which the venv does not see. `ensure()` APPENDS
that directory to `sys.path`, so every package the venv has (numpy, yaml, ...) is still found
first and only what the venv lacks (rospy, genpy, rosbag, rosgraph, the `*_msgs` packages) comes
from Debian, then imports what the project uses; when something is missing it raises
`Ros1Unavailable` naming the apt packages (`APT_PACKAGES`, which `launch_scripts/_sysdeps.sh`
installs). Nothing here imports ROS 1 at module import: `sim_bridge` and `reemc_tools` import
this module freely.

Also here, for the bridge and the tools, with no ROS 1 import:

* `configure_network()`: ROS 1 stays on this host unless `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`
  says otherwise (the project's one "network allowed" switch, as for DDS): `ROS_MASTER_URI`
  must name a loopback host, `ROS_IP` is 127.0.0.1 (rospy then binds its XML-RPC and TCPROS
  servers to loopback: `rosgraph.network.get_bind_address`), `ROS_HOSTNAME` is unset or loopback;
* `master_call()`, `wait_for_master()`: the master's XML-RPC API with a bounded wait;
* `to_ros1()`, `from_ros1()`: the Cyclone twins of `sim_bridge.msgs` to genpy messages and back
  (the same fields; ROS 1's `Header.seq` added, `builtin_interfaces` Time/Duration as genpy's).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import sys
import time
import xmlrpc.client
from collections.abc import MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

#: where Debian's python3-* packages live
DEBIAN_DIST_PACKAGES = Path("/usr/lib/python3/dist-packages")
#: the Debian packages the ROS 1 transport and its tests use (launch_scripts/_sysdeps.sh
#: installs the same list; a test holds the two together)
APT_PACKAGES: tuple[str, ...] = (
    "ros-core",  # rosmaster, rostopic, rosnode, rosbag commands and their Python packages
    "python3-rosmaster",
    "python3-rospy",
    "python3-rostopic",
    "python3-rosnode",
    "python3-rosbag",
    "python3-rosgraph",
    "python3-genpy",
    "python3-std-msgs",
    "python3-sensor-msgs",
    "python3-geometry-msgs",
    "python3-trajectory-msgs",
    "python3-nav-msgs",
    "python3-rosgraph-msgs",
    # the .msg files (/usr/share/<pkg>/msg): msgs/tests/ros1_golden.py copies them
    "ros-std-msgs",
    "ros-sensor-msgs",
    "ros-geometry-msgs",
    "ros-trajectory-msgs",
    "ros-nav-msgs",
    "ros-rosgraph-msgs",
)
#: the modules `ensure()` imports (one per package above that carries Python)
MODULES: tuple[str, ...] = (
    "genpy",
    "rosgraph",
    "rospy",
    "rosbag",
    "std_msgs.msg",
    "sensor_msgs.msg",
    "geometry_msgs.msg",
    "trajectory_msgs.msg",
    "nav_msgs.msg",
    "rosgraph_msgs.msg",
)
#: the ROS 1 graph's default port (`roscore`'s); tests pick a free one
DEFAULT_MASTER_PORT = 11311
LOOPBACK = "127.0.0.1"
#: the environment variable that lets ROS 1 (and DDS: sim_bridge.dds) use the real network
NETWORK_SWITCH = "ROS_AUTOMATIC_DISCOVERY_RANGE"


class Ros1Unavailable(ImportError):
    """Debian's ROS 1 Python packages are not installed (or not importable)."""


class Ros1ConfigError(RuntimeError):
    """The ROS 1 environment would put traffic on a real network (or is malformed)."""


# --------------------------------------------------------------------------------------------
# importing Debian's ROS 1


def install_hint() -> str:
    return "sudo apt-get install --no-install-recommends " + " ".join(APT_PACKAGES)


def ensure(dist_packages: Path | str | None = None) -> None:
    """Make Debian's rospy, genpy, rosbag, rosgraph and message packages importable, appending
    `dist_packages` (default `DEBIAN_DIST_PACKAGES`, or `REEMC_ROS1_DIST_PACKAGES`) to
    `sys.path` once, and import them; raises Ros1Unavailable naming the apt packages."""
    where = Path(
        dist_packages or os.environ.get("REEMC_ROS1_DIST_PACKAGES") or DEBIAN_DIST_PACKAGES
    )
    if str(where) not in sys.path:
        sys.path.append(str(where))
    missing: list[str] = []
    for mod in MODULES:
        try:
            importlib.import_module(mod)
        except ImportError as e:
            missing.append(f"{mod} ({e})")
    if missing:
        raise Ros1Unavailable(
            f"ROS 1 is not importable from {where}: {'; '.join(missing)}. Debian's ROS 1 "
            f"packages are needed: {install_hint()} (launch_scripts/_sysdeps.sh installs them "
            "when run as root)"
        )


def message_class(ros1_type: str) -> type:
    """The genpy class of `pkg/Type` (after `ensure()`)."""
    pkg, _, name = ros1_type.partition("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as e:
        raise Ros1Unavailable(f"no ROS 1 message class {ros1_type!r}: {e}") from e


# --------------------------------------------------------------------------------------------
# network safety


def _is_loopback_host(host: str) -> bool:
    return host == "localhost" or host.startswith("127.") or host == "::1"


def master_uri(port: int = DEFAULT_MASTER_PORT) -> str:
    return f"http://{LOOPBACK}:{port}"


def configure_network(env: MutableMapping[str, str] | None = None) -> str:
    """Keep ROS 1 on this host; returns a one-line description. Raises Ros1ConfigError.

    Unless `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`: `ROS_MASTER_URI` (default
    http://127.0.0.1:11311) must name a loopback host, `ROS_IP` is set to 127.0.0.1 where unset
    and must be loopback, and `ROS_HOSTNAME` must be unset or loopback."""
    env = os.environ if env is None else env
    uri = env.get("ROS_MASTER_URI", "").strip() or master_uri()
    parsed = urlparse(uri)
    if parsed.scheme != "http" or not parsed.hostname or parsed.port is None:
        raise Ros1ConfigError(f"ROS_MASTER_URI={uri!r}: expected http://HOST:PORT")
    if env.get(NETWORK_SWITCH, "").strip().upper() == "SUBNET":
        return f"{NETWORK_SWITCH}=SUBNET: network allowed, ROS_MASTER_URI={uri}"
    env["ROS_MASTER_URI"] = uri
    if not _is_loopback_host(parsed.hostname):
        raise Ros1ConfigError(
            f"ROS_MASTER_URI={uri} is not on loopback: ROS 1 would leave this host. Use "
            f"http://127.0.0.1:PORT, or set {NETWORK_SWITCH}=SUBNET to allow the network."
        )
    ip = env.setdefault("ROS_IP", LOOPBACK).strip()
    if not _is_loopback_host(ip):
        raise Ros1ConfigError(
            f"ROS_IP={ip} is not loopback; unset it or use 127.0.0.1 "
            f"(or {NETWORK_SWITCH}=SUBNET to allow the network)"
        )
    host = env.get("ROS_HOSTNAME", "").strip()
    if host and not _is_loopback_host(host):
        raise Ros1ConfigError(
            f"ROS_HOSTNAME={host} is not loopback; unset it "
            f"(or {NETWORK_SWITCH}=SUBNET to allow the network)"
        )
    return f"loopback only (ROS_MASTER_URI={uri}, ROS_IP={ip})"


# --------------------------------------------------------------------------------------------
# the master's XML-RPC API (stdlib only)


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> Any:
        conn = super().make_connection(host)
        conn.timeout = self.timeout_s
        return conn


def master_call(uri: str, method: str, *args: Any, timeout_s: float = 2.0) -> Any:
    """Call `method(caller_id, *args)` on the master at `uri`; returns its value.
    Raises OSError (unreachable, timed out) or RuntimeError (the master said no)."""
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))
    try:
        code, msg, value = getattr(proxy, method)("/reemc_probe", *args)
    except (OSError, xmlrpc.client.Error) as e:
        raise OSError(f"{method} to {uri}: {e}") from e
    if code != 1:
        raise RuntimeError(f"{method} to {uri}: {msg}")
    return value


def wait_for_master(uri: str, timeout_s: float = 10.0, poll_s: float = 0.05) -> Any:
    """Poll `getSystemState` until the master at `uri` answers; its answer. TimeoutError
    (naming ROS_MASTER_URI) after `timeout_s`."""
    end = time.monotonic() + timeout_s
    last: Exception | None = None
    while True:
        try:
            return master_call(uri, "getSystemState", timeout_s=max(0.1, min(1.0, timeout_s)))
        except (OSError, RuntimeError) as e:
            last = e
        if time.monotonic() >= end:
            raise TimeoutError(
                f"no ROS 1 master answered at ROS_MASTER_URI={uri} within {timeout_s:.1f} s "
                f"({last})"
            )
        time.sleep(poll_s)


# --------------------------------------------------------------------------------------------
# Cyclone twins (sim_bridge.msgs) <-> genpy


def _ros1_name(cls: type) -> str:
    """`sensor_msgs::msg::dds_::JointState_` -> `sensor_msgs/JointState`."""
    pkg, _, _, name = cls.__idl_typename__.split("::")  # type: ignore[attr-defined]
    return f"{pkg}/{name[:-1]}"


def to_ros1(m: Any) -> Any:
    """A `sim_bridge.msgs` message as the genpy message of the same ROS 1 type (after
    `ensure()`): the same field names and values; `Header.seq` 0 (rospy's publisher numbers
    it), builtin_interfaces Time/Duration as genpy.Time/Duration."""
    import genpy

    name = _ros1_name(type(m))
    if name == "builtin_interfaces/Time":
        return genpy.Time(int(m.sec), int(m.nanosec))
    if name == "builtin_interfaces/Duration":
        return genpy.Duration(int(m.sec), int(m.nanosec))
    out = message_class(name)()
    for f in dataclasses.fields(m):
        if f.name not in out.__slots__:
            raise TypeError(f"{name} has no field {f.name!r} in ROS 1")
        setattr(out, f.name, _value_to_ros1(getattr(m, f.name)))
    return out


def _value_to_ros1(v: Any) -> Any:
    if dataclasses.is_dataclass(v):
        return to_ros1(v)
    if isinstance(v, list | tuple):
        return [_value_to_ros1(x) for x in v]
    return v


def from_ros1(m: Any) -> Any:
    """A genpy message as its `sim_bridge.msgs` twin (ROS 1's `Header.seq` is dropped)."""
    from sim_bridge import msgs

    pkg, _, name = m._type.partition("/")
    cls = msgs.ROS_TYPES.get(f"{pkg}/msg/{name}")
    if cls is None:
        raise TypeError(f"no sim_bridge.msgs twin of ROS 1 type {m._type}")
    return cls(**{f.name: _value_from_ros1(getattr(m, f.name)) for f in dataclasses.fields(cls)})


def _value_from_ros1(v: Any) -> Any:
    import genpy

    from sim_bridge import msgs

    if isinstance(v, genpy.Time):
        return msgs.Time(sec=int(v.secs), nanosec=int(v.nsecs))
    if isinstance(v, genpy.Duration):
        return msgs.Duration(sec=int(v.secs), nanosec=int(v.nsecs))
    if isinstance(v, genpy.Message):
        return from_ros1(v)
    if isinstance(v, list | tuple):
        return [_value_from_ros1(x) for x in v]
    return v
