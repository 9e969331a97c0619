"""The bridge's loop logic with a fake DDS layer (no participant)."""

import json
import logging

import numpy as np
import pytest

from sim_bridge import msgs
from sim_bridge.bridge import Bridge, BridgeOptions, RateLimitedWarning
from sim_bridge.cli import contract_period, main
from sim_bridge.sim import Sim

T = 20_000_000  # ns per control tick


def js(t_ns: int, names: list[str], pos: list[float]) -> msgs.JointState:
    return msgs.JointState(
        header=msgs.Header(stamp=msgs.time_from_ns(t_ns)), name=names, position=pos
    )


class FakeIO:
    """Records publishes; answers take_commands from a script keyed by the last stamp."""

    def __init__(self, script=None) -> None:
        self.published: list[int] = []
        self.messages: list = []
        self.script = script or (lambda t_ns, n: [])
        self.resets: list[msgs.String] = []
        self.calls = 0

    def publish(self, m, clock=True, ground_truth=True) -> None:
        self.published.append(msgs.ns_from_time(m.joint_states.header.stamp))
        self.messages.append(m)

    def take_commands(self, timeout_s=0.0):
        self.calls += 1
        return self.script(self.published[-1], self.calls)

    def take_resets(self):
        out, self.resets = self.resets, []
        return out

    def matched_command_writers(self) -> int:
        return 0

    def diagnose(self) -> str:
        return "DIAGNOSIS"


def test_lockstep_applies_only_the_command_stamped_for_the_tick():
    sim = Sim()

    def script(t_ns, n):
        if n % 2 == 0:
            return []
        stale = [js(t_ns - T, ["leg_left_1_joint"], [0.3])] if t_ns else []  # earlier tick
        return [
            *stale,
            js(t_ns + T, ["leg_left_1_joint"], [0.4]),  # future
            js(t_ns, ["leg_left_1_joint"], [0.1]),  # this tick: left hip yaw
        ]

    io = FakeIO(script)
    b = Bridge(sim, io, BridgeOptions(lockstep=True, lockstep_timeout_s=0.2))
    stats = b.run_lockstep(max_ticks=5)
    assert io.published == [k * T for k in range(5)]
    assert stats.commands_accepted == 5
    assert stats.commands_stale == 4  # the stale one of each tick after the first
    assert stats.commands_future == 5
    assert stats.lockstep_timeouts == 0
    assert sim.targets[sim.joint_index["leg_left_1_joint"]] == 0.1


def test_lockstep_merges_partial_commands_of_one_tick():
    sim = Sim()
    calls = {"n": 0}

    def script(t_ns, n):
        calls["n"] += 1
        if calls["n"] % 2 == 1:  # both halves already arrived, left and right in two messages
            return [js(t_ns, ["leg_left_4_joint"], [1.0])]
        return [js(t_ns, ["leg_right_4_joint"], [1.1])]

    b = Bridge(sim, FakeIO(script), BridgeOptions(lockstep=True, lockstep_timeout_s=0.2))
    b.run_lockstep(max_ticks=1)
    assert sim.targets[sim.joint_index["leg_left_4_joint"]] == 1.0
    assert sim.targets[sim.joint_index["leg_right_4_joint"]] == 1.1


def test_lockstep_applies_a_repeated_answer_once():
    """The node answers a republished tick again; the second copy is counted, not applied."""
    sim = Sim()

    def script(t_ns, n):
        return [js(t_ns, ["leg_left_4_joint"], [1.0]), js(t_ns, ["leg_left_4_joint"], [1.0])]

    b = Bridge(sim, FakeIO(script), BridgeOptions(lockstep=True, lockstep_timeout_s=0.2))
    stats = b.run_lockstep(max_ticks=3)
    assert stats.commands_accepted == 3
    assert stats.commands_repeated >= 3
    assert stats.lockstep_timeouts == 0


def test_lockstep_timeout_keeps_targets_and_republishes(caplog):
    sim = Sim()
    io = FakeIO()
    opts = BridgeOptions(lockstep=True, lockstep_timeout_s=0.06, lockstep_republish_s=0.02)
    b = Bridge(sim, io, opts)
    with caplog.at_level(logging.WARNING, logger="sim_bridge"):
        stats = b.run_lockstep(max_ticks=3)
    assert stats.lockstep_timeouts == 3
    assert stats.lockstep_republished >= 3
    assert io.published[:2] == [0, 0]  # tick 0 sent again while waiting
    np.testing.assert_array_equal(sim.targets, sim.default_pose)
    assert "keeping previous targets" in caplog.text


def test_rejected_command_answers_the_tick_without_touching_targets(caplog):
    sim = Sim()
    nan = [float("nan")]
    b = Bridge(
        sim,
        FakeIO(lambda t, n: [js(t, ["leg_left_1_joint"], nan)] if n % 2 else []),
        BridgeOptions(lockstep=True, lockstep_timeout_s=1.0),
    )
    with caplog.at_level(logging.WARNING, logger="sim_bridge"):
        stats = b.run_lockstep(max_ticks=4)
    assert stats.commands_rejected == {"non_finite": 4}
    assert stats.lockstep_timeouts == 0
    assert stats.wall_time_s < 0.5  # did not wait for the timeout
    np.testing.assert_array_equal(sim.targets, sim.default_pose)
    assert caplog.text.count("rejected /joint_commands") == 1  # rate limited


def test_reset_topic():
    sim = Sim()
    io = FakeIO(lambda t, n: [js(t, ["leg_left_1_joint"], [0.2])])
    b = Bridge(sim, io, BridgeOptions(lockstep=True))
    b.run_lockstep(max_ticks=3)
    io.resets = [msgs.String(data=json.dumps({"seed": 4, "pose": {"leg_left_4_joint": 1.0}}))]
    b.run_lockstep(max_ticks=1)
    assert b.stats.resets == 1
    assert io.published[-1] == 0  # sim time back to zero
    io.resets = [msgs.String(data="not json"), msgs.String(data='{"pose": {"x": 1}}')]
    b.run_lockstep(max_ticks=1)
    assert b.stats.resets == 1  # both rejected


def test_realtime_applies_commands_between_chunks():
    sim = Sim()

    def script(t_ns, n):
        return [js(t_ns, ["leg_right_1_joint"], [0.15])] if n == 3 else []

    b = Bridge(sim, FakeIO(script), BridgeOptions())
    stats = b.run_realtime(duration_s=0.2)
    assert stats.ticks == 10
    assert stats.commands_accepted == 1
    assert sim.targets[sim.joint_index["leg_right_1_joint"]] == 0.15
    assert stats.real_time_factor == pytest.approx(1.0, abs=0.1)
    assert b._chunk_steps() == 1  # 5 ms physics chunks with the project's MJCF


def test_rate_limited_warning(caplog):
    w = RateLimitedWarning(logging.getLogger("sim_bridge.t"), interval_s=10.0)
    with caplog.at_level(logging.WARNING):
        for _ in range(5):
            w.warn("k", "hello")
        w.warn("other", "bye")
    assert caplog.text.count("hello") == 1
    assert caplog.text.count("bye") == 1


def test_cli_viewer_needs_display(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["--viewer", "--ticks", "1"]) == 2
    assert "needs a display" in capsys.readouterr().err


def test_contract_period_checks_joint_set(tmp_path):
    sim = Sim()
    c = {"control_period_s": 0.02, "joints": [{"name": n} for n in sim.joint_names]}
    (tmp_path / "policy.json").write_text(json.dumps(c))
    assert contract_period(tmp_path, sim.joint_names) == 0.02
    c["joints"] = [*c["joints"][:-1], {"name": "arm_left_1_joint"}]
    (tmp_path / "policy.json").write_text(json.dumps(c))
    with pytest.raises(SystemExit, match="arm_left_1_joint"):
        contract_period(tmp_path, sim.joint_names)


def test_realtime_diagnoses_a_silent_command_topic_once(caplog):
    b = Bridge(Sim(), FakeIO(), BridgeOptions(report_every_s=0.1))
    with caplog.at_level(logging.WARNING, logger="sim_bridge"):
        b.run_realtime(duration_s=0.3)
    assert caplog.text.count("DIAGNOSIS") == 1


def test_republishing_a_tick_keeps_lockstep_deterministic():
    """A republished sample is the same sample: noise is drawn once per tick."""
    from sim_bridge.sim import NoiseConfig, SimConfig

    cfg = SimConfig(noise=NoiseConfig(gyro_std=0.05, joint_pos_std=0.01))

    def run(answer_after: int) -> tuple[list, FakeIO]:
        """Answer a tick once the bridge has published it `answer_after` times."""
        io = FakeIO()

        def script(t_ns, n):
            if io.published.count(t_ns) < answer_after:
                return []
            return [js(t_ns, ["leg_left_3_joint"], [-0.5 + 1e-3 * (t_ns // T)])]

        io.script = script
        sim = Sim(cfg)
        opts = BridgeOptions(lockstep=True, lockstep_timeout_s=1.0, lockstep_republish_s=0.005)
        Bridge(sim, io, opts).run_lockstep(max_ticks=6)
        return [m.joint_states.position for m in io.messages], io

    direct, _ = run(1)
    delayed, io = run(3)  # no answer at first: the bridge republishes each tick twice
    assert len(delayed) > len(direct)
    dedup = [p for i, p in enumerate(delayed) if i == 0 or io.published[i] != io.published[i - 1]]
    assert dedup == direct
    for i in range(1, len(delayed)):
        if io.published[i] == io.published[i - 1]:
            assert delayed[i] == delayed[i - 1]  # identical sample, not new noise
