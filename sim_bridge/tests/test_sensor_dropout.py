"""Real-time sensor dropouts (--sensor-dropout T:D, for the soak): the ticks in a window publish
no sensors, the others do."""

from __future__ import annotations

from sim_bridge import msgs
from sim_bridge.bridge import Bridge, BridgeOptions, Topics, in_windows
from sim_bridge.sim import Sim


class RtIO:
    topics = Topics()
    trajectory_joints: dict = {}  # noqa: RUF012

    def __init__(self) -> None:
        self.sent: list[tuple[int, bool]] = []

    def publish(self, m, clock=True, ground_truth=True, sensors=True) -> None:
        self.sent.append((msgs.ns_from_time(m.joint_states.header.stamp), sensors))

    def take_all_commands(self, timeout_s=0.0):
        return []

    def take_resets(self):
        return []

    def matched_command_writers(self) -> int:
        return 1


def test_in_windows():
    w = ((0.05, 0.04),)
    assert [in_windows(t, w) for t in (0.04, 0.05, 0.08, 0.09)] == [False, True, True, False]


def test_realtime_dropout_skips_exactly_the_window_ticks():
    io = RtIO()
    # ticks at 0.02 k; the window [0.05, 0.09) holds k = 3 and 4
    b = Bridge(Sim(), io, BridgeOptions(sensor_dropouts=((0.05, 0.04),)))
    stats = b.run_realtime(max_ticks=8)
    off = [t // 20_000_000 for t, on in io.sent if not on]
    assert off == [3, 4], io.sent
    assert stats.sensor_dropout_ticks == 2
