"""Teleop on /cmd_vel (geometry_msgs/Twist): keyboard with teleop_twist_keyboard's layout, or a
gamepad through the Linux joystick device (/dev/input/js*).

Keyboard (as teleop_twist_keyboard):

    Moving around:        Holonomic (shift):     speed steps:
       u    i    o           U    I    O           q/z : all speeds x1.1 / x0.9
       j    k    l           J    K    L           w/x : linear only
       m    ,    .           M    <    >           e/c : angular only
    k / any other key: stop          Ctrl-C: quit

Every command is clamped to the policy contract's command ranges (weights/<policy>/policy.json
`commands`: the paper's vx [-0.3, 1.0] m/s, vy [-0.3, 0.3] m/s, yaw rate [-0.5, 0.5] rad/s) and
republished at --rate Hz (the node zeroes a command older than its cmd_timeout_s).

Gamepad: left stick up/down = vx, left stick left/right = vy, right stick left/right = yaw rate,
full deflection = the contract's limit; hold the enable button (default 4, LB) to move.
"""

from __future__ import annotations

import argparse
import os
import select
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from reemc_tools import netns
from reemc_tools.topics import command_ranges, default_policy

# key -> (x, y, z, th) as in teleop_twist_keyboard
MOVE_BINDINGS: dict[str, tuple[int, int, int, int]] = {
    "i": (1, 0, 0, 0),
    "o": (1, 0, 0, -1),
    "j": (0, 0, 0, 1),
    "l": (0, 0, 0, -1),
    "u": (1, 0, 0, 1),
    ",": (-1, 0, 0, 0),
    ".": (-1, 0, 0, 1),
    "m": (-1, 0, 0, -1),
    "O": (1, -1, 0, 0),
    "I": (1, 0, 0, 0),
    "J": (0, 1, 0, 0),
    "L": (0, -1, 0, 0),
    "U": (1, 1, 0, 0),
    "<": (-1, 0, 0, 0),
    ">": (-1, -1, 0, 0),
    "M": (-1, 1, 0, 0),
    "t": (0, 0, 1, 0),
    "b": (0, 0, -1, 0),
}
SPEED_BINDINGS: dict[str, tuple[float, float]] = {
    "q": (1.1, 1.1),
    "z": (0.9, 0.9),
    "w": (1.1, 1.0),
    "x": (0.9, 1.0),
    "e": (1.0, 1.1),
    "c": (1.0, 0.9),
}


def key_map_help() -> str:
    """The keyboard part of this module's docstring: its heading and the key map under it (the
    map is its own paragraph, so the heading alone says nothing a user can drive with)."""
    paras = (__doc__ or "").split("\n\n")
    i = next((k for k, p in enumerate(paras) if p.startswith("Keyboard")), None)
    return "" if i is None else "\n\n".join(paras[i : i + 2])


def clamp(cmd: Sequence[float], lower: Sequence[float], upper: Sequence[float]) -> list[float]:
    return [min(max(float(c), lo), hi) for c, lo, hi in zip(cmd, lower, upper, strict=True)]


@dataclass
class KeyTeleop:
    """teleop_twist_keyboard's state: direction (x, y, th) and speed/turn magnitudes."""

    lower: list[float]
    upper: list[float]
    speed: float = 0.5
    turn: float = 0.5
    x: int = 0
    y: int = 0
    th: int = 0
    quit: bool = False
    max_speed: float = field(init=False)
    max_turn: float = field(init=False)

    def __post_init__(self) -> None:
        # speed steps stop growing where they can no longer raise any clamped command
        self.max_speed = max(abs(v) for v in (*self.lower[:2], *self.upper[:2]))
        self.max_turn = max(abs(self.lower[2]), abs(self.upper[2]))
        self.speed = min(self.speed, self.max_speed)
        self.turn = min(self.turn, self.max_turn)

    def press(self, key: str) -> None:
        if key == "\x03":  # Ctrl-C
            self.quit = True
        elif key in MOVE_BINDINGS:
            self.x, self.y, _, self.th = MOVE_BINDINGS[key]
        elif key in SPEED_BINDINGS:
            fs, ft = SPEED_BINDINGS[key]
            self.speed = min(self.speed * fs, self.max_speed)
            self.turn = min(self.turn * ft, self.max_turn)
        else:  # 'k' and every other key: stop (as teleop_twist_keyboard)
            self.x = self.y = self.th = 0

    def command(self) -> list[float]:
        raw = [self.x * self.speed, self.y * self.speed, self.th * self.turn]
        return clamp(raw, self.lower, self.upper)

    def status(self) -> str:
        vx, vy, wz = self.command()
        return (
            f"speed {self.speed:.2f} turn {self.turn:.2f} | cmd vx {vx:+.2f} vy {vy:+.2f} "
            f"yaw {wz:+.2f}"
        )


# ---------------------------------------------------------------------------------------------
# gamepad: Linux joystick API (struct js_event { u32 time; s16 value; u8 type; u8 number; })

JS_EVENT = struct.Struct("<IhBB")
JS_BUTTON, JS_AXIS, JS_INIT = 0x01, 0x02, 0x80


@dataclass
class JoyTeleop:
    lower: list[float]
    upper: list[float]
    axis_vx: int = 1  # left stick vertical (up = negative)
    axis_vy: int = 0  # left stick horizontal (left = negative)
    axis_yaw: int = 3  # right stick horizontal
    enable_button: int = 4  # LB; -1 = always enabled
    deadzone: float = 0.08
    axes: dict[int, float] = field(default_factory=dict)
    buttons: dict[int, bool] = field(default_factory=dict)

    def feed(self, event: bytes) -> None:
        _t, value, typ, number = JS_EVENT.unpack(event)
        typ &= ~JS_INIT
        if typ == JS_AXIS:
            self.axes[number] = value / 32767.0
        elif typ == JS_BUTTON:
            self.buttons[number] = value != 0

    def _axis(self, n: int) -> float:
        v = max(-1.0, min(1.0, self.axes.get(n, 0.0)))
        return 0.0 if abs(v) < self.deadzone else v

    def command(self) -> list[float]:
        if self.enable_button >= 0 and not self.buttons.get(self.enable_button, False):
            return [0.0, 0.0, 0.0]
        # stick up / left = positive (ROS: x forward, y left, yaw counter-clockwise)
        s = [-self._axis(self.axis_vx), -self._axis(self.axis_vy), -self._axis(self.axis_yaw)]
        return clamp(
            [
                v * (hi if v > 0 else -lo)
                for v, lo, hi in zip(s, self.lower, self.upper, strict=True)
            ],
            self.lower,
            self.upper,
        )


def find_joystick() -> Path | None:
    js = sorted(Path("/dev/input").glob("js*")) if Path("/dev/input").is_dir() else []
    return js[0] if js else None


# ---------------------------------------------------------------------------------------------
# the loop


class _Terminal:
    """Raw single-key input from a tty (or plain reads from a pipe)."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.fd = stream.fileno()
        self.saved: Any = None
        if os.isatty(self.fd):
            import termios
            import tty

            self.saved = termios.tcgetattr(self.fd)
            tty.setraw(self.fd)

    def read(self, timeout_s: float) -> str | None:
        r, _, _ = select.select([self.fd], [], [], timeout_s)
        if not r:
            return None
        ch = os.read(self.fd, 1)
        return ch.decode(errors="replace") if ch else "\x03"  # EOF = quit

    def restore(self) -> None:
        if self.saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)


def _publisher(topic: str) -> Callable[[Sequence[float]], None]:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    dds.configure_cyclone()
    dp = dds.make_participant(dds.domain_id_from_env())
    w = DataWriter(dp, Topic(dp, dds.dds_topic_name(topic), msgs.Twist), qos=dds.reliable_qos())
    graph = dds.GraphAnnouncer(dp, "teleop")
    graph.announce([], [w])

    def publish(c: Sequence[float]) -> None:
        w.write(
            msgs.Twist(
                linear=msgs.Vector3(x=c[0], y=c[1], z=0.0),
                angular=msgs.Vector3(x=0.0, y=0.0, z=c[2]),
            )
        )

    return publish


def run_keyboard(
    teleop: KeyTeleop,
    publish: Callable[[Sequence[float]], None],
    rate_hz: float,
    stream: Any = None,
    out: Any = None,
    duration_s: float = 0.0,
) -> None:
    term = _Terminal(stream or sys.stdin)
    out = out or sys.stderr
    period = 1.0 / rate_hz
    end = time.monotonic() + duration_s if duration_s else None
    # the terminal is raw: every line needs its carriage return
    out.write(key_map_help().replace("\n", "\r\n") + "\r\n")
    try:
        next_t = time.monotonic()
        while not teleop.quit and (end is None or time.monotonic() < end):
            key = term.read(max(0.0, next_t - time.monotonic()))
            if key is not None:
                teleop.press(key)
                out.write("\r" + teleop.status() + "   ")
                out.flush()
            if time.monotonic() >= next_t:
                publish(teleop.command())
                next_t += period
        publish([0.0, 0.0, 0.0])
    finally:
        term.restore()
        out.write("\r\n")


def run_gamepad(
    joy: JoyTeleop,
    device: BinaryIO,
    publish: Callable[[Sequence[float]], None],
    rate_hz: float,
    duration_s: float = 0.0,
) -> None:
    period = 1.0 / rate_hz
    end = time.monotonic() + duration_s if duration_s else None
    fd = device.fileno()
    next_t = time.monotonic()
    buf = b""
    try:
        while end is None or time.monotonic() < end:
            r, _, _ = select.select([fd], [], [], max(0.0, next_t - time.monotonic()))
            if r:
                chunk = os.read(fd, JS_EVENT.size * 16)
                if not chunk:
                    break
                buf += chunk
                while len(buf) >= JS_EVENT.size:
                    joy.feed(buf[: JS_EVENT.size])
                    buf = buf[JS_EVENT.size :]
            if time.monotonic() >= next_t:
                publish(joy.command())
                next_t += period
    except KeyboardInterrupt:
        pass
    finally:
        publish([0.0, 0.0, 0.0])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="teleop",
        description="Teleop on /cmd_vel (keyboard, or gamepad where /dev/input/js* exists)",
        epilog=key_map_help() or None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--policy", help="contract for the command ranges (default: the demo's)")
    p.add_argument("--topic", default="/cmd_vel")
    p.add_argument("--rate", type=float, default=20.0, help="republish rate (Hz)")
    p.add_argument("--speed", type=float, default=0.5, help="initial linear speed (m/s)")
    p.add_argument("--turn", type=float, default=0.5, help="initial yaw rate (rad/s)")
    p.add_argument(
        "--mode",
        choices=("auto", "keyboard", "gamepad"),
        default="auto",
        help="auto: gamepad when a /dev/input/js* exists",
    )
    p.add_argument("--device", help="joystick device (default: first /dev/input/js*)")
    p.add_argument("--enable-button", type=int, default=4, help="gamepad deadman (-1: none)")
    p.add_argument("--axes", default="1,0,3", help="gamepad axes vx,vy,yaw (default 1,0,3)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    p.add_argument(
        "--join",
        metavar="DEMO_OUT",
        help="publish inside the network namespace of a running demo (its output folder)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.join:
        pid = int((Path(a.join) / "netns.pid").read_text())
        rest = [x for x in (argv if argv is not None else sys.argv[1:])]
        i = rest.index("--join")
        rest = rest[:i] + rest[i + 2 :]
        os.execvp(
            "nsenter",
            netns.join_netns_argv(pid, [sys.executable, "-m", "reemc_tools.teleop", *rest]),
        )
    lower, upper = command_ranges(Path(a.policy) if a.policy else default_policy())
    dev = Path(a.device) if a.device else find_joystick()
    mode = a.mode if a.mode != "auto" else ("gamepad" if dev is not None else "keyboard")
    publish = _publisher(a.topic)
    print(
        f"teleop ({mode}) on {a.topic}; limits vx [{lower[0]}, {upper[0]}] vy [{lower[1]}, "
        f"{upper[1]}] yaw [{lower[2]}, {upper[2]}]",
        file=sys.stderr,
    )
    if mode == "gamepad":
        if dev is None:
            print("no joystick device (/dev/input/js*)", file=sys.stderr)
            return 2
        ax = [int(v) for v in a.axes.split(",")]
        joy = JoyTeleop(lower, upper, ax[0], ax[1], ax[2], a.enable_button)
        with dev.open("rb", buffering=0) as f:
            run_gamepad(joy, f, publish, a.rate, a.duration)
    else:
        kt = KeyTeleop(lower, upper, speed=a.speed, turn=a.turn)
        run_keyboard(kt, publish, a.rate, duration_s=a.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
