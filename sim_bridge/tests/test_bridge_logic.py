"""The bridge's loop logic with a fake DDS layer (no participant)."""

import json
import logging

import numpy as np
import pytest

from sim_bridge import msgs
from sim_bridge.bridge import Bridge, BridgeOptions, RateLimitedWarning, Topics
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
        self.events: list[tuple] = []

    def publish(self, m, clock=True, ground_truth=True, sensors=True, imu=True) -> None:
        t = msgs.ns_from_time(m.joint_states.header.stamp)
        self.events.append(("sensors" if sensors else "clock", t))
        if sensors and not imu:
            self.events.append(("no_imu", t))
        if not sensors:
            return
        self.published.append(t)
        self.messages.append(m)

    def publish_cmd_vel(self, cmd) -> None:
        self.events.append(("cmd_vel", cmd))

    def publish_variant(self, text) -> None:
        self.events.append(("variant", text))

    def take_commands(self, timeout_s=0.0):
        self.calls += 1
        return self.script(self.published[-1], self.calls)

    # the default profile: /joint_commands only, no trajectory controllers
    trajectory_joints: dict = {}  # noqa: RUF012
    topics = Topics()

    def take_all_commands(self, timeout_s=0.0):
        return [("", c) for c in self.take_commands(timeout_s)]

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


def test_realtime_factor_window_restarts_at_a_reset(caplog):
    """After a reset the factor is reported over sim time since the reset, not over a window
    that began before it (which logged nothing for as long as the sim had run, then ~0)."""
    io = FakeIO()
    b = Bridge(Sim(), io, BridgeOptions(report_every_s=0.1))
    real_take = io.take_resets
    done = []

    def take_resets():
        if not done and b.sim.time_s >= 0.35:  # after three reports
            done.append(True)
            io.resets.append(msgs.String(data=""))
        return real_take()

    io.take_resets = take_resets
    with caplog.at_level(logging.INFO, logger="sim_bridge"):
        b.run_realtime(duration_s=0.8)
    factors = [
        float(r.getMessage().split()[2])
        for r in caplog.records
        if "real-time factor" in r.getMessage()
    ]
    assert b.stats.resets == 1
    assert len(factors) >= 6, factors  # reports go on right after the reset …
    assert min(factors) > 0.5, factors  # … each over its own 0.1 s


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


# --------------------------------------------------------------------------------------------
# playing a scenario (sim_bridge --scenario)


def _play(**kw):
    from sim_bridge.play import ScenarioPlay, scenario_sim_config
    from sim_bridge.scenario import CommandRanges, CommandScript, CommandStep, Scenario
    from sim_bridge.sim import SimConfig
    from sim_bridge.variant import Variant

    scenario = Scenario(
        name="t",
        variant=kw.pop("variant", Variant(name="t", payload_kg=5.0)),
        commands=CommandScript(
            steps=(CommandStep(0.0, (0.2, 0.0, 0.0)), CommandStep(0.06, (0.5, 0.1, -0.2)))
        ),
        duration_s=0.2,
        **kw,
    )
    play = ScenarioPlay(scenario, CommandRanges((-0.3, -0.3, -0.5), (1.0, 0.3, 0.5)))
    return play, Sim(scenario_sim_config(scenario, SimConfig()))


def test_scenario_command_for_tick_k_is_published_after_answer_k_minus_1_before_sensors_k():
    play, sim = _play()
    io = FakeIO(lambda t_ns, n: [js(t_ns, ["leg_left_1_joint"], [0.01])])
    b = Bridge(sim, io, BridgeOptions(lockstep=True, lockstep_timeout_s=0.2), play=play)
    stats = b.run_lockstep(duration_s=0.1)
    seq = [e for e in io.events if e[0] in ("cmd_vel", "sensors")]
    # cmd(t0) sensors(t0) cmd(t1) sensors(t1) ...: each tick's command just before its sensors
    for k in range(5):
        cmd, sens = seq[2 * k], seq[2 * k + 1]
        assert sens == ("sensors", k * T)
        assert cmd == ("cmd_vel", play.command(k * T / 1e9))
    assert seq[2][1] == (0.2, 0.0, 0.0)
    assert seq[6][1] == (0.5, 0.1, -0.2)  # tick 3 (t = 0.06 s): the step at 0.06 s
    assert stats.scenario == "t"
    assert stats.variant["payload_kg"] == 5.0
    assert json.loads(stats.to_json())["variant"]["name"] == "t"


def test_scenario_sensor_dropout_publishes_no_sensors_and_does_not_wait():
    from sim_bridge.scenario import Fault

    play, sim = _play(faults=(Fault("sensor_dropout", 0.04, 0.06),))
    io = FakeIO(lambda t_ns, n: [js(t_ns, ["leg_left_1_joint"], [0.01])])
    b = Bridge(sim, io, BridgeOptions(lockstep=True, lockstep_timeout_s=2.0), play=play)
    stats = b.run_lockstep(duration_s=0.2)
    assert io.published == [k * T for k in range(10) if k not in (2, 3, 4)]
    assert [t for kind, t in io.events if kind == "clock"] == [2 * T, 3 * T, 4 * T]
    assert stats.sensor_dropout_ticks == 3
    assert stats.lockstep_timeouts == 0
    assert stats.ticks == 10
    # the first tick after it: /joint_states alone (answered at once: its IMU never went out)
    assert [t for kind, t in io.events if kind == "no_imu"] == [5 * T]
    assert stats.lockstep_republished == 0


def test_after_a_dropout_the_imu_follows_when_the_node_waits_for_it():
    from sim_bridge.scenario import Fault

    play, sim = _play(faults=(Fault("sensor_dropout", 0.02, 0.02),))
    io = FakeIO()
    # a node that answers only once it has the IMU too: the tick after the dropout is re-sent
    # whole after the hold, and answered then
    io.script = lambda t_ns, n: (
        [] if io.events[-1] == ("no_imu", t_ns) else [js(t_ns, ["leg_left_1_joint"], [0.0])]
    )
    b = Bridge(sim, io, BridgeOptions(lockstep=True, lockstep_timeout_s=2.0), play=play)
    stats = b.run_lockstep(duration_s=0.08)
    assert io.published == [0, 2 * T, 2 * T, 3 * T]
    assert stats.lockstep_timeouts == 0
    assert stats.lockstep_republished == 0


def test_scenario_command_drop_ignores_the_answers_of_those_ticks():
    from sim_bridge.scenario import Fault

    play, sim = _play(faults=(Fault("command_drop", 0.04, 0.04),))
    i = sim.joint_index["leg_left_1_joint"]
    seen = []

    def script(t_ns, n):
        seen.append(sim.targets[i])
        return [js(t_ns, ["leg_left_1_joint"], [0.01 * (t_ns // T + 1)])]

    b = Bridge(sim, FakeIO(script), BridgeOptions(lockstep=True, lockstep_timeout_s=0.2), play=play)
    stats = b.run_lockstep(duration_s=0.12)
    assert stats.command_drop_ticks == 2
    assert stats.commands_accepted == 4
    # ticks 2 and 3 answered 0.03 and 0.04, ignored: tick 4 still holds tick 1's 0.02
    assert seen[4] == pytest.approx(0.02)
    assert sim.targets[i] == pytest.approx(0.06)


def test_scenario_needs_lockstep():
    play, sim = _play()
    with pytest.raises(ValueError, match="lockstep"):
        Bridge(sim, FakeIO(), BridgeOptions(lockstep=False), play=play)


def test_cli_variant_options_build_the_variant():
    from sim_bridge.cli import build_parser
    from sim_bridge.cli_variant import variant_from_args
    from sim_bridge.variant import Variant

    args = build_parser().parse_args(
        [
            "--payload-kg",
            "10",
            "--kp-scale",
            "0.6",
            "--effort-limits",
            "urdf",
            "--imu-rpy-deg",
            "3,0,0",
            "--latency-periods",
            "2",
            "--gains",
            "3000,10",
            "--joint-gain-scale",
            "leg_left_4_joint=0.5:1.2",
            "--friction",
            "0.3",
            "--joint-offset",
            "leg_left_1_joint=0.01",
        ]
    )
    v = variant_from_args(args)
    assert v == Variant(
        name="custom",
        payload_kg=10.0,
        kp_scale=0.6,
        effort_limits="urdf",
        imu_rpy_deg=(3.0, 0.0, 0.0),
        latency_periods=2.0,
        gains=(3000.0, 10.0),
        joint_gain_scale=(("leg_left_4_joint", 0.5, 1.2),),
        friction=0.3,
        encoder_offsets=(("leg_left_1_joint", 0.01),),
    )
    assert variant_from_args(build_parser().parse_args([])) == Variant()


def test_cli_refuses_a_broken_variant_or_scenario(tmp_path, capsys):
    f = tmp_path / "v.yaml"
    f.write_text("payload_body: torso\n")
    assert main(["--variant", str(f), "--ticks", "1"]) == 2
    assert "unknown body 'torso'" in capsys.readouterr().err
    b = tmp_path / "b.yaml"
    b.write_text("scenarios:\n  - {name: s1, duration_s: 1, variant: {kp_scale: -1}}\n")
    assert main(["--scenario", str(b), "--scenario-name", "s1", "--policy", "x"]) == 2
    assert "'s1'" in capsys.readouterr().err
    assert main(["--scenario", str(b), "--scenario-name", "s1"]) == 2
    assert "--policy" in capsys.readouterr().err


def test_reset_hold_keeps_the_reset_pose_then_applies_commands():
    """`hold_s` in /sim/reset: commands in the first hold_s of sim time are counted as held and
    not applied (the reset pose stays, as on a gantry); then they apply. A bad hold_s is a
    rejected reset."""
    sim = Sim()
    io = FakeIO(lambda t, n: [js(t, ["leg_left_1_joint"], [0.2])])
    b = Bridge(sim, io, BridgeOptions(lockstep=True))
    i = sim.joint_names.index("leg_left_1_joint")
    b.run_lockstep(max_ticks=2)
    assert sim.targets[i] == pytest.approx(0.2)
    io.resets = [msgs.String(data=json.dumps({"seed": 0, "hold_s": 0.05}))]
    b.run_lockstep(max_ticks=2)  # the answers to the ticks at 0 and 20 ms: within the hold
    assert b.stats.commands_held == 2
    assert sim.targets[i] == pytest.approx(sim.default_pose[i])
    b.run_lockstep(max_ticks=2)  # 40 ms still held, 60 ms applied
    assert b.stats.commands_held == 3
    assert sim.targets[i] == pytest.approx(0.2)
    io.resets = [
        msgs.String(data=json.dumps({"hold_s": -1})),
        msgs.String(data='{"hold_s": NaN}'),
        msgs.String(data=json.dumps({"hold_s": 60})),
    ]
    b.run_lockstep(max_ticks=1)
    assert b.stats.resets == 1  # all three rejected
