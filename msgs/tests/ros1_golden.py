#!/usr/bin/env python3
"""Golden fixtures of the ROS 1 message types the node speaks, from Debian's genpy (issue 32).

The types: std_msgs String, Bool, Header, Float64MultiArray, Float32MultiArray; geometry_msgs
Twist, TwistStamped; sensor_msgs JointState, Imu; nav_msgs Odometry; rosgraph_msgs Clock, Log
(/rosout); trajectory_msgs JointTrajectory; and every type they include.

The md5sums, definitions and bytes come from an implementation independent of ours: Debian
bookworm's genpy classes (python3-genpy, python3-*-msgs; ros_comm 1.15, the TCPROS of Kinetic
and Melodic), imported from the venv through `sim_bridge.ros1.ensure()`. A Rust test builds
the same messages from the JSON's plain values, serialises them, and compares md5sum, full
definition text and bytes.

Run from the repository root (re-running must leave `git status` clean; `--check` compares
instead of writing, exit 1 on a difference):

    .venv/bin/python msgs/tests/ros1_golden.py [--check]

Outputs:
  msgs/tests/ros1_golden.json      per type: md5sum, full_text, msg_file, depends, examples
  msgs/ros1/<pkg>/msg/<Type>.msg   Debian's .msg file of each type and of every type it
                                   includes, byte for byte (BSD, header comments kept), so the
                                   Rust build needs no ROS installed

The JSON (`FORMAT` below says it in the file itself):

  {"format": ..., "generator": ..., "debian": {package: version},
   "types": {"pkg/Type": {"md5sum": _md5sum, "full_text": _full_text,
                          "msg_file": "msgs/ros1/pkg/msg/Type.msg",
                          "depends": ["pkg/Type", ...]   (every included type, as in full_text),
                          "examples": [{"name": str, "value": {...}, "hex": str}]}}}

`types` holds the node's types (with examples) and every type they include (examples empty).
A `value` names every field of the .msg in its order, recursively: numbers as JSON numbers
(float32 fields hold values exact in float32), strings, booleans, arrays as lists, nested
messages as objects, `time` and `duration` as {"secs": int, "nsecs": int}. `hex` is the
message as genpy's serialize() writes it: little endian, strings and variable arrays prefixed
with a uint32 length, fixed arrays without; no TCPROS 4-byte message length in front.
"""

from __future__ import annotations

import argparse
import io
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

from sim_bridge import ros1

ROOT = Path(__file__).resolve().parents[2]
JSON_PATH = ROOT / "msgs" / "tests" / "ros1_golden.json"
MSG_DIR = ROOT / "msgs" / "ros1"
SHARE = Path("/usr/share")

FORMAT = (
    "types[pkg/Type]: md5sum (genpy _md5sum), full_text (genpy _full_text), msg_file (Debian's "
    ".msg, copied), depends (included types), examples[]: name, value (every field by its .msg "
    "name; time/duration as {secs, nsecs}; float32 values exact in float32), hex (genpy "
    "serialize(): little endian, no TCPROS length prefix)"
)
#: the Debian packages whose classes and .msg files these are (their versions go in the JSON)
DEBIAN_PACKAGES = (
    "python3-genpy",
    "python3-std-msgs",
    "python3-geometry-msgs",
    "python3-sensor-msgs",
    "python3-nav-msgs",
    "python3-trajectory-msgs",
    "python3-rosgraph-msgs",
)

LEFT_LEG = [f"leg_left_{i}_joint" for i in range(1, 7)]


def _t(secs: int, nsecs: int) -> dict[str, int]:
    return {"secs": secs, "nsecs": nsecs}


def _header(seq: int, secs: int, nsecs: int, frame_id: str) -> dict[str, Any]:
    return {"seq": seq, "stamp": _t(secs, nsecs), "frame_id": frame_id}


def _v3(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _cov(n: int, first: float, step: float) -> list[float]:
    """n distinct values first, first + step, ... (exact in binary: step a power of two)."""
    return [first + i * step for i in range(n)]


HEADER = _header(4242, 1_735_120_800, 123_456_789, "base_link")
TWIST = {"linear": _v3(0.5, -0.25, 0.0), "angular": _v3(0.0, 0.0, 0.3)}

#: the node's types and their examples: (name, value)
EXAMPLES: dict[str, list[tuple[str, dict[str, Any]]]] = {
    "std_msgs/String": [
        ("walk", {"data": "walk"}),
        ("empty", {"data": ""}),
        ("utf8", {"data": "héllo ✓"}),  # the length prefix counts bytes
    ],
    "std_msgs/Bool": [("true", {"data": True}), ("false", {"data": False})],
    "std_msgs/Header": [
        ("stamped", HEADER),
        ("empty_frame", _header(0, 0, 0, "")),
    ],
    "std_msgs/Float64MultiArray": [
        (
            "one_dim",
            {
                "layout": {
                    "dim": [{"label": "joints", "size": 3, "stride": 3}],
                    "data_offset": 0,
                },
                "data": [0.1, -2.5, 3.141592653589793],
            },
        ),
        (
            "two_dims_offset",
            {
                "layout": {
                    "dim": [
                        {"label": "rows", "size": 2, "stride": 4},
                        {"label": "cols", "size": 2, "stride": 2},
                    ],
                    "data_offset": 1,
                },
                "data": [-1e-9, 1.0, 2.0, 3.0, 4.0],
            },
        ),
    ],
    "std_msgs/Float32MultiArray": [
        (
            "observation",
            {
                "layout": {
                    "dim": [{"label": "obs", "size": 5, "stride": 5}],
                    "data_offset": 0,
                },
                "data": [0.5, -1.25, 3.0, 1024.0, -0.0078125],
            },
        ),
    ],
    "geometry_msgs/Twist": [("walk_and_turn", TWIST)],
    "geometry_msgs/TwistStamped": [("stamped", {"header": HEADER, "twist": TWIST})],
    "sensor_msgs/JointState": [
        (
            "full",
            {
                "header": _header(1001, 12, 340_000_000, ""),
                "name": LEFT_LEG[:3],
                "position": [0.01, -0.52, 1.04],
                "velocity": [0.0, -0.125, 2.5],
                "effort": [-12.5, 40.0, 3.25],
            },
        ),
        (
            "targets_only",  # as /joint_commands: names and positions, no velocity or effort
            {
                "header": _header(7, 0, 20_000_000, ""),
                "name": LEFT_LEG,
                "position": [0.0, 0.1, -0.2, 0.3, -0.4, 0.5],
                "velocity": [],
                "effort": [],
            },
        ),
    ],
    "sensor_msgs/Imu": [
        (
            "pal_imu_link",
            {
                "header": _header(99, 5, 500_000_000, "imu_link"),
                "orientation": {"x": 0.9998, "y": 0.01, "z": -0.015, "w": 0.0123},
                "orientation_covariance": _cov(9, 0.001, 0.0009765625),
                "angular_velocity": _v3(0.01, -0.02, 0.3),
                "angular_velocity_covariance": _cov(9, 0.5, 0.0625),
                "linear_acceleration": _v3(0.12, -0.05, -9.81),
                "linear_acceleration_covariance": _cov(9, 2.0, 0.25),
            },
        ),
    ],
    "nav_msgs/Odometry": [
        (
            "ground_truth",
            {
                "header": _header(3, 7, 80_000_000, "world"),
                "child_frame_id": "base_link",
                "pose": {
                    "pose": {
                        "position": {"x": 1.5, "y": -0.25, "z": 0.81},
                        "orientation": {
                            "x": 0.0,
                            "y": 0.0,
                            "z": 0.3826834,
                            "w": 0.9238795,
                        },
                    },
                    "covariance": _cov(36, 0.0, 0.015625),
                },
                "twist": {
                    "twist": {
                        "linear": _v3(1.0, 0.05, 0.0),
                        "angular": _v3(0.0, 0.0, -0.5),
                    },
                    "covariance": _cov(36, -1.0, 0.03125),
                },
            },
        ),
    ],
    "rosgraph_msgs/Clock": [("tick", {"clock": _t(12, 340_000_000)})],
    "rosgraph_msgs/Log": [
        (
            "info",  # /rosout; level is a byte (INFO = 2)
            {
                "header": _header(5, 1_735_120_800, 500_000_000, ""),
                "level": 2,
                "name": "/policy_node",
                "msg": "mode STANDING -> WALKING",
                "file": "src/io/node.rs",
                "function": "run",
                "line": 123,
                "topics": ["/rosout", "/policy/state"],
            },
        ),
    ],
    "trajectory_msgs/JointTrajectory": [
        (
            "two_points",
            {
                "header": _header(11, 3, 60_000_000, "base_link"),
                "joint_names": LEFT_LEG,
                "points": [
                    {
                        "positions": [0.0, 0.1, -0.2, 0.3, -0.4, 0.5],
                        "velocities": [0.5, 0.25, 0.0, -0.25, -0.5, 1.0],
                        "accelerations": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
                        "effort": [10.0, 20.0, 30.0, 40.0, 50.0, 60.0],
                        "time_from_start": _t(0, 20_000_000),
                    },
                    {
                        "positions": [0.01, 0.11, -0.21, 0.31, -0.41, 0.51],
                        "velocities": [],
                        "accelerations": [],
                        "effort": [],
                        "time_from_start": _t(1, 40_000_000),
                    },
                ],
            },
        ),
        (
            "start_now",  # as the node sends it: stamp zero, one point one period ahead
            {
                "header": _header(1, 0, 0, ""),
                "joint_names": LEFT_LEG,
                "points": [
                    {
                        "positions": [0.0, 0.1, -0.2, 0.3, -0.4, 0.5],
                        "velocities": [],
                        "accelerations": [],
                        "effort": [],
                        "time_from_start": _t(0, 20_000_000),
                    }
                ],
            },
        ),
    ],
}


# --------------------------------------------------------------------------------------------


def build(slot_type: str, value: Any) -> Any:
    """A genpy value of `slot_type` ("float64[9]", "std_msgs/Header", "time", ...) from plain
    data; a message must name every field, in any order."""
    import genpy

    base, is_array = re.subn(r"\[\d*\]$", "", slot_type)
    if is_array:
        return [build(base, v) for v in value]
    if base == "time":
        return genpy.Time(value["secs"], value["nsecs"])
    if base == "duration":
        return genpy.Duration(value["secs"], value["nsecs"])
    if "/" not in base and base != "Header":
        return value  # a primitive
    cls = ros1.message_class("std_msgs/Header" if base == "Header" else base)
    if set(value) != set(cls.__slots__):
        raise ValueError(f"{cls._type}: fields {sorted(value)} != {sorted(cls.__slots__)}")
    return cls(
        **{
            name: build(typ, value[name])
            for name, typ in zip(cls.__slots__, cls._slot_types, strict=True)
        }
    )


def ordered(slot_type: str, value: Any) -> Any:
    """`value` with every message's keys in the .msg's field order (for the JSON)."""
    base, is_array = re.subn(r"\[\d*\]$", "", slot_type)
    if is_array:
        return [ordered(base, v) for v in value]
    if base in ("time", "duration") or ("/" not in base and base != "Header"):
        return value
    cls = ros1.message_class("std_msgs/Header" if base == "Header" else base)
    return {
        name: ordered(typ, value[name])
        for name, typ in zip(cls.__slots__, cls._slot_types, strict=True)
    }


def depends(cls: type) -> list[str]:
    """Every type `cls` includes, in its full_text's order ("MSG: pkg/Type" lines)."""
    return re.findall(r"^MSG: (\S+)$", cls._full_text, re.M)  # type: ignore[attr-defined]


def msg_file(ros1_type: str) -> tuple[Path, Path]:
    """(Debian's .msg, our copy) of `pkg/Type`."""
    pkg, _, name = ros1_type.partition("/")
    return SHARE / pkg / "msg" / f"{name}.msg", MSG_DIR / pkg / "msg" / f"{name}.msg"


def debian_versions() -> dict[str, str]:
    r = subprocess.run(
        ["dpkg-query", "-W", "-f=${Package} ${Version}\n", *DEBIAN_PACKAGES],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(line.split(" ", 1) for line in r.stdout.splitlines())


def generate() -> tuple[str, dict[Path, bytes]]:
    """(the JSON text, {our .msg path: its bytes})."""
    ros1.ensure()
    types: dict[str, Any] = {}
    files: dict[Path, bytes] = {}

    def entry(name: str, examples: list[tuple[str, dict[str, Any]]]) -> None:
        cls = ros1.message_class(name)
        src, dst = msg_file(name)
        files[dst] = src.read_bytes()
        out = []
        for ex_name, value in examples:
            buf = io.BytesIO()
            build(name, value).serialize(buf)
            out.append(
                {
                    "name": ex_name,
                    "value": ordered(name, value),
                    "hex": buf.getvalue().hex(),
                }
            )
        types[name] = {
            "md5sum": cls._md5sum,
            "full_text": cls._full_text,
            "msg_file": str(dst.relative_to(ROOT)),
            "depends": depends(cls),
            "examples": out,
        }

    for name, examples in EXAMPLES.items():
        entry(name, examples)
    for name in list(types):
        for dep in types[name]["depends"]:
            if dep not in types:
                entry(dep, [])
    doc = {
        "format": FORMAT,
        "generator": "msgs/tests/ros1_golden.py",
        "debian": debian_versions(),
        "types": dict(sorted(types.items())),
    }
    return json.dumps(doc, indent=1, ensure_ascii=False) + "\n", files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--check", action="store_true", help="compare with the files, write nothing")
    args = p.parse_args(argv)
    text, files = generate()
    if args.check:
        stale = [str(JSON_PATH)] if not JSON_PATH.exists() or JSON_PATH.read_text() != text else []
        stale += [str(f) for f, b in files.items() if not f.exists() or f.read_bytes() != b]
        have = set(MSG_DIR.rglob("*.msg")) if MSG_DIR.exists() else set()
        stale += [f"{f} (not generated)" for f in sorted(have - set(files))]
        for s in stale:
            print(f"stale: {s}", file=sys.stderr)
        return 1 if stale else 0
    JSON_PATH.write_text(text)
    for f, b in files.items():
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b)
    print(f"wrote {JSON_PATH.relative_to(ROOT)} ({len(text)} chars) and {len(files)} .msg files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
