"""The MDP's pure functions on constructed states: every reward term, observation, clock."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from robot_states import mstate, standing

from reemc_train import mdp
from reemc_train.robot import Robot
from reemc_train.robot_state import robot_consts

CFG = mdp.EnvConfig(dr=mdp.DomainRandomization(enabled=False))
WALK = (0.5, 0.0, 0.0)
W = CFG.rewards


def test_paper_weights_are_the_published_ones() -> None:
    p = mdp.PAPER_REWARDS
    assert (p.lin_vel_tracking, p.yaw_rate_tracking, p.lin_vel_z, p.ang_vel_xy) == (3, 3, -2, -0.1)
    assert (p.orientation, p.torque, p.action_rate, p.stand_still) == (-10, -0.0002, -0.01, -0.5)
    assert (p.termination, p.stance_contact, p.swing_velocity, p.contact_force) == (
        -1,
        0.02,
        0.2,
        -0.01,
    )
    assert (p.gait_phase, p.joint_vel_rate, p.pose, p.head_over_base) == (1, -0.001, -0.4, -2)
    assert p.base_height == -100
    # ours, off in the paper's configuration
    assert p.feet_separation == 0 and p.feet_slip == 0
    assert p.stand_drift == 0 and p.stand_feet_down == 0
    # the shipped configuration differs in the two clock-indicator weights and our two terms
    diff = {n for n in mdp.REWARD_NAMES if getattr(p, n) != getattr(mdp.WALK_REWARDS, n)}
    assert diff == {"stance_contact", "swing_velocity", "feet_separation", "feet_slip"}


@pytest.fixture(scope="module")
def rc(robot: Robot) -> mdp.RobotConsts:
    return robot_consts(robot, CFG)


def terms(rc, rs, ms, action=None, done=False) -> dict[str, float]:
    a = jnp.zeros(12) if action is None else action
    t = mdp.reward_terms(CFG, rc, rs, ms, a, jnp.asarray(done))
    return {k: float(v) for k, v in t.items()}


def quat_axis_angle(axis, angle) -> jnp.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return jnp.asarray(np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis])


def test_every_weight_has_a_term(rc) -> None:
    # the paper's 17 and our feet_separation, feet_slip, stand_drift, stand_feet_down and
    # self_contact
    assert set(terms(rc, standing(rc), mstate(rc))) == set(mdp.REWARD_NAMES)
    assert len(mdp.REWARD_NAMES) == 22


def test_stand_feet_down_counts_feet_in_the_air_at_a_standing_command(rc) -> None:
    def air(rs: mdp.RobotState, cmd=(0.0, 0.0, 0.0)) -> float:
        raw = mdp.raw_terms(CFG, rc, rs, mstate(rc, cmd), jnp.zeros(12), jnp.asarray(False))
        return float(raw["stand_feet_down"])

    w = rc.mass * 9.81
    assert air(standing(rc)) == 0.0
    # one foot carrying the whole weight: stance_contact pays it as it pays both feet at half,
    # this term charges the lifted one
    one = standing(rc, foot_force=jnp.array([w, 0.0]))
    assert air(one) == 1.0
    paid = [terms(rc, r, mstate(rc))["stance_contact"] for r in (one, standing(rc))]
    assert paid[0] == pytest.approx(paid[1])
    # a sole touching with less than 5 % of the weight is in the air; both up count 2
    assert air(standing(rc, foot_force=jnp.array([0.04 * w, 0.96 * w]))) == 1.0
    assert air(standing(rc, foot_force=jnp.zeros(2))) == 2.0
    # walking commands step as the clock asks: nothing charged
    assert air(one, cmd=(0.5, 0.0, 0.0)) == 0.0
    cfg = dataclasses.replace(CFG, rewards=dataclasses.replace(W, stand_feet_down=-1.0))
    t = mdp.reward_terms(cfg, rc, one, mstate(rc), jnp.zeros(12), jnp.asarray(False))
    assert float(t["stand_feet_down"]) == -1.0


def test_stand_drift_charges_base_motion_at_a_standing_command(rc) -> None:
    def drift(rs: mdp.RobotState, cmd=(0.0, 0.0, 0.0)) -> float:
        raw = mdp.raw_terms(CFG, rc, rs, mstate(rc, cmd), jnp.zeros(12), jnp.asarray(False))
        return float(raw["stand_drift"])

    assert drift(standing(rc)) == pytest.approx(0.0, abs=1e-5)
    # a 0.04 m/s creep costs in proportion (not squared), whichever way the base faces
    creep = jnp.array([0.024, -0.032, 0.0])
    assert drift(standing(rc, base_linvel=creep)) == pytest.approx(0.04, rel=1e-4)
    turned = quat_axis_angle([0, 0, 1], 1.0)
    assert drift(standing(rc, base_linvel=creep, base_quat=turned)) == pytest.approx(0.04, rel=1e-4)
    # vertical motion is lin_vel_z's; the yaw rate counts; a push's kick is bounded at 2
    assert drift(standing(rc, base_linvel=jnp.array([0.0, 0.0, 0.3]))) == pytest.approx(0, abs=1e-5)
    assert drift(standing(rc, gyro=jnp.array([0.0, 0.0, -0.1]))) == pytest.approx(0.1, rel=1e-4)
    assert drift(standing(rc, base_linvel=jnp.array([5.0, 0.0, 0.0]))) == pytest.approx(2.0)
    # at a walking command the tracking terms judge the base's speed, not this one
    assert drift(standing(rc, base_linvel=creep), cmd=(0.5, 0.0, 0.0)) == 0.0
    # weighted once, by its weight (off unless a run sets it)
    cfg = dataclasses.replace(CFG, rewards=dataclasses.replace(W, stand_drift=-2.0))
    rs, ms = standing(rc, base_linvel=creep), mstate(rc)
    t = mdp.reward_terms(cfg, rc, rs, ms, jnp.zeros(12), jnp.asarray(False))["stand_drift"]
    assert float(t) == pytest.approx(-0.08, rel=1e-4)


def test_feet_slip_charges_a_sole_moving_in_contact(rc) -> None:
    still = terms(rc, standing(rc), mstate(rc))["feet_slip"]
    assert still == 0.0
    # left sole loaded and sliding 0.3 m/s forward, 0.4 m/s sideways: 0.25 (m/s)^2
    sliding = jnp.array([[0.3, 0.4, 0.0], [0.0, 0.0, 0.0]])
    t = terms(rc, standing(rc, foot_linvel=sliding), mstate(rc))["feet_slip"]
    assert t == pytest.approx(W.feet_slip * 0.25, rel=1e-5) and t < 0
    # the same speed in the air (swing), or straight down onto the floor, costs nothing
    w = rc.mass * 9.81
    air = standing(rc, foot_linvel=sliding, foot_force=jnp.array([0.0, w]))
    assert terms(rc, air, mstate(rc))["feet_slip"] == 0.0
    down = standing(rc, foot_linvel=jnp.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert terms(rc, down, mstate(rc))["feet_slip"] == 0.0
    # bounded: a foot flung at 10 m/s counts as 3 m/s
    flung = standing(rc, foot_linvel=jnp.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert terms(rc, flung, mstate(rc))["feet_slip"] == pytest.approx(W.feet_slip * 9.0)


def test_feet_separation_charges_the_soles_overlap(rc, robot: Robot) -> None:
    # the threshold lies between where the soles touch and the standing width, both from the
    # MJCF: the distance is measured between the sole sites, each foot's box sits further out
    import mujoco

    m, d = robot.model, mujoco.MjData(robot.model)
    d.qpos[:] = robot.init_qpos
    mujoco.mj_forward(m, d)
    site = [d.site(n).xpos[1] for n in ("left_sole", "right_sole")]
    box = [d.geom(n).xpos[1] for n in ("left_foot", "right_foot")]
    standing_width = site[0] - site[1]
    touching = standing_width - (box[0] - box[1] - 2 * m.geom("left_foot").size[1])
    assert touching < CFG.feet_separation_min < standing_width, (touching, standing_width)
    assert terms(rc, standing(rc), mstate(rc))["feet_separation"] == 0.0  # 0.15 m apart
    close = jnp.array([[0.0, 0.05, 0.0], [0.0, -0.05, 0.0]])  # 0.10 m: 4 cm overlap
    t = terms(rc, standing(rc, foot_pos=close), mstate(rc))["feet_separation"]
    assert t == pytest.approx(W.feet_separation * 0.04, rel=1e-4) and t < 0
    # measured sideways in the heading frame: turned 90 deg, the world's x is sideways
    turned = standing(
        rc,
        base_quat=quat_axis_angle([0, 0, 1], math.pi / 2),
        foot_pos=jnp.array([[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]]),
    )
    assert terms(rc, turned, mstate(rc))["feet_separation"] == pytest.approx(t, rel=1e-4)
    # crossed feet are charged more than touching ones
    crossed = jnp.array([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]])
    assert terms(rc, standing(rc, foot_pos=crossed), mstate(rc))["feet_separation"] < t


def test_perfect_standing_scores_tracking_only(rc) -> None:
    t = terms(rc, standing(rc), mstate(rc, tick=0))  # tick+1 is double support
    assert t["lin_vel_tracking"] == pytest.approx(3.0)
    assert t["yaw_rate_tracking"] == pytest.approx(3.0)
    for k in (
        "lin_vel_z",
        "ang_vel_xy",
        "orientation",
        "torque",
        "action_rate",
        "stand_still",
        "termination",
        "contact_force",
        "gait_phase",
        "joint_vel_rate",
        "pose",
        "base_height",
        "swing_velocity",
    ):
        assert t[k] == pytest.approx(0.0, abs=1e-6), k
    # double support, half the weight on each foot: w * (0.5 + 0.5)
    assert t["stance_contact"] == pytest.approx(W.stance_contact, rel=1e-4)
    assert t["head_over_base"] == pytest.approx(0.0, abs=1e-9)


def test_velocity_tracking_kernels(rc) -> None:
    ms = mstate(rc, cmd=(1.0, 0.0, 0.5))
    t = terms(rc, standing(rc), ms)
    assert t["lin_vel_tracking"] == pytest.approx(3 * math.exp(-1 / CFG.tracking_sigma), rel=1e-5)
    assert t["yaw_rate_tracking"] == pytest.approx(
        3 * math.exp(-0.25 / CFG.tracking_sigma), rel=1e-5
    )
    # velocity is measured in the heading frame: a robot facing +y walking along +y tracks vx
    q = quat_axis_angle([0, 0, 1], math.pi / 2)
    rs = standing(
        rc, base_quat=q, base_linvel=jnp.array([0.0, 1.0, 0.0]), gyro=jnp.array([0, 0, 0.5])
    )
    t = terms(rc, rs, ms)
    assert t["lin_vel_tracking"] == pytest.approx(3.0, rel=1e-5)
    assert t["yaw_rate_tracking"] == pytest.approx(3.0, rel=1e-5)


def test_penalties_signs_and_magnitudes(rc) -> None:
    ms = mstate(rc, cmd=(0.5, 0.0, 0.0))
    t = terms(rc, standing(rc, base_linvel=jnp.array([0.5, 0, 0.3])), ms)
    assert t["lin_vel_z"] == pytest.approx(-2 * 0.09, rel=1e-5)
    t = terms(rc, standing(rc, gyro=jnp.array([0.3, 0.4, 0.0])), ms)
    assert t["ang_vel_xy"] == pytest.approx(-0.1 * 0.25, rel=1e-5)
    t = terms(rc, standing(rc, base_quat=quat_axis_angle([1, 0, 0], 0.1)), ms)
    assert t["orientation"] == pytest.approx(-10 * 0.01, rel=1e-4)
    tau = jnp.array([3.0, 4.0] + [0.0] * 10)
    t = terms(rc, standing(rc, tau=tau), ms)
    assert t["torque"] == pytest.approx(-0.0002 * (5.0 + 7.0), rel=1e-5)
    t = terms(rc, standing(rc), ms, action=jnp.full(12, 0.5))
    assert t["action_rate"] == pytest.approx(-0.01 * 12 * 0.25, rel=1e-5)
    t = terms(rc, standing(rc), ms, done=True)
    assert t["termination"] == -1.0
    w = rc.mass * 9.81
    t = terms(rc, standing(rc, foot_force=jnp.array([1600.0, w / 2])), ms)
    assert t["contact_force"] == pytest.approx(-0.01 * 100.0, rel=1e-4)
    qd = jnp.full(12, 1.0)
    t = terms(rc, standing(rc, qd=qd), ms)  # from rest: (1-0)^2 + (1-0+0)^2 per joint
    assert t["joint_vel_rate"] == pytest.approx(-0.001 * 24.0, rel=1e-5)
    dq = rc.default_q + 0.1
    t = terms(rc, standing(rc, q=dq), ms)
    assert t["pose"] == pytest.approx(-0.4 * 12 * 0.01, rel=1e-4)
    t = terms(rc, standing(rc, head_pos=jnp.array([0.3, 0.4, 1.4])), ms)
    assert t["head_over_base"] == pytest.approx(-2 * 0.25, rel=1e-5)
    t = terms(rc, standing(rc, base_pos=jnp.array([0, 0, 0.7])), ms)
    assert t["base_height"] == pytest.approx(-100 * 0.01, rel=1e-4)


def test_stand_still_only_below_threshold(rc) -> None:
    rs = standing(rc, q=rc.default_q + 0.1)
    assert terms(rc, rs, mstate(rc, cmd=(0.05, 0, 0)))["stand_still"] == pytest.approx(
        -0.5 * 1.2, rel=1e-4
    )
    assert terms(rc, rs, mstate(rc, cmd=(0.3, 0, 0)))["stand_still"] == 0.0


def _tick_in(rc, lo: float, hi: float) -> int:
    """A tick whose *next* phase lies in [lo, hi)."""
    cyc = CFG.clock.cycle_s / rc.dt
    for k in range(int(cyc)):
        ph = ((k + 1) * rc.dt / CFG.clock.cycle_s) % 1
        if lo <= ph < hi:
            return k
    raise AssertionError


def test_clock_terms_follow_the_schedule(rc) -> None:
    d = CFG.clock.double_support_s / CFG.clock.cycle_s
    k_left_swing = _tick_in(rc, d + 0.05, 0.45)
    w = rc.mass * 9.81
    ms = mstate(rc, cmd=WALK, tick=k_left_swing)
    # right foot carries the weight, left foot swings fast: both terms positive
    good = standing(
        rc, foot_force=jnp.array([0.0, w]), foot_linvel=jnp.array([[1.0, 0, 0], [0, 0, 0]])
    )
    t = terms(rc, good, ms)
    assert t["stance_contact"] == pytest.approx(W.stance_contact, rel=1e-4)
    assert t["swing_velocity"] == pytest.approx(W.swing_velocity, rel=1e-4)
    # the wrong foot in the air: both negative
    bad = standing(
        rc, foot_force=jnp.array([w, 0.0]), foot_linvel=jnp.array([[0, 0, 0], [1.0, 0, 0]])
    )
    t = terms(rc, bad, ms)
    assert t["stance_contact"] == pytest.approx(-W.stance_contact, rel=1e-4)
    assert t["swing_velocity"] == pytest.approx(-W.swing_velocity, rel=1e-4)
    # lifting the left foot as the clock asks is a phase change: +1; lifting the right is not
    assert terms(rc, good, ms)["gait_phase"] == 1.0
    assert terms(rc, bad, ms)["gait_phase"] == 0.0
    assert terms(rc, standing(rc), ms)["gait_phase"] == 0.0  # nothing changed


def test_zero_command_asks_both_feet_down(rc) -> None:
    """At a zero command the gated clock pays standing on both feet, not stepping in place."""
    d = CFG.clock.double_support_s / CFG.clock.cycle_s
    k = _tick_in(rc, d + 0.05, 0.45)  # the clock is in left swing
    w = rc.mass * 9.81
    stand, walk = mstate(rc, tick=k), mstate(rc, cmd=WALK, tick=k)
    assert bool(mdp.standing_command(CFG, stand.command))
    phase = mdp.clock_phase(CFG.clock, jnp.asarray(k + 1), rc.dt)
    assert tuple(bool(x) for x in mdp.target_stance(CFG, phase, stand.command)) == (True, True)
    assert tuple(bool(x) for x in mdp.target_stance(CFG, phase, walk.command)) == (False, True)
    both = standing(rc, foot_force=jnp.array([w / 2, w / 2]))
    lifted = standing(rc, foot_force=jnp.array([0.0, w]))
    # both feet loaded: full stance reward when standing, nothing while the clock swings left
    assert terms(rc, both, stand)["stance_contact"] == pytest.approx(W.stance_contact, rel=1e-4)
    assert terms(rc, both, walk)["stance_contact"] == pytest.approx(0.0, abs=1e-6)
    swinging = standing(rc, foot_linvel=jnp.array([[1.0, 0, 0], [0, 0, 0]]))
    assert terms(rc, swinging, stand)["swing_velocity"] == pytest.approx(-W.swing_velocity)
    assert terms(rc, lifted, stand)["gait_phase"] == 0.0  # lifting a foot to march earns nothing
    assert terms(rc, lifted, walk)["gait_phase"] == 1.0
    # the paper's configuration keeps the clock running at a zero command
    paper = dataclasses.replace(CFG, stand_at_zero_command=False)
    assert tuple(bool(x) for x in mdp.target_stance(paper, phase, stand.command)) == (False, True)
    t = mdp.reward_terms(paper, rc, lifted, stand, jnp.zeros(12), jnp.asarray(False))
    assert float(t["gait_phase"]) == 1.0


def test_gait_phase_pays_once_per_segment(rc) -> None:
    """A foot chattering in and out of contact must not be paid again and again."""
    d = CFG.clock.double_support_s / CFG.clock.cycle_s
    k = _tick_in(rc, d + 0.05, 0.4)
    w = rc.mass * 9.81
    ms = mstate(rc, cmd=WALK, tick=k)
    lifted = standing(rc, foot_force=jnp.array([0.0, w]))
    out = mdp.step_mdp(CFG, rc, lifted, ms, jnp.zeros(12))
    assert float(out.terms["gait_phase"]) == 1.0
    assert int(out.ms.segment) == 1 and bool(out.ms.segment_rewarded)
    down = mdp.step_mdp(CFG, rc, standing(rc), out.ms, jnp.zeros(12))  # foot taps down
    assert float(down.terms["gait_phase"]) == 0.0
    up = mdp.step_mdp(CFG, rc, lifted, down.ms, jnp.zeros(12))  # and lifts again: not paid
    assert float(up.terms["gait_phase"]) == 0.0
    # an episode starts in double support having been "paid": standing earns nothing
    ms0 = mdp.reset_mdp(CFG, rc, standing(rc), jax.random.PRNGKey(0))
    assert float(mdp.step_mdp(CFG, rc, standing(rc), ms0, jnp.zeros(12)).terms["gait_phase"]) == 0


def test_clock_phase_and_schedule() -> None:
    c = mdp.WALK_CLOCK
    assert c.cycle_s == pytest.approx(1.0)
    assert mdp.PAPER_CLOCK.cycle_s == pytest.approx(2.2)
    dt = 0.02
    assert float(mdp.clock_phase(c, jnp.asarray(0), dt)) == 0.0
    assert float(mdp.clock_phase(c, jnp.asarray(25), dt)) == pytest.approx(0.5)
    assert float(mdp.clock_phase(c, jnp.asarray(50), dt)) == pytest.approx(0.0, abs=1e-6)
    s = lambda p: tuple(bool(x) for x in mdp.desired_stance(c, jnp.asarray(p)))  # noqa: E731
    assert s(0.05) == (True, True)  # double support [0, 0.1)
    assert s(0.3) == (False, True)  # left swing
    assert s(0.55) == (True, True)
    assert s(0.8) == (True, False)  # right swing
    x = mdp.clock_inputs(jnp.asarray(0.25))
    assert np.allclose(x, [1.0, 0.0], atol=1e-6)


def test_observation_layout_and_scaling(rc) -> None:
    assert mdp.OBS_SIZE == 45
    q = quat_axis_angle([0, 1, 0], 0.2)  # pitched forward by 0.2 rad
    qj = rc.default_q + jnp.arange(12) * 0.01
    qd = jnp.arange(12) * 0.1
    la = jnp.linspace(-1, 1, 12)
    rs = standing(rc, base_quat=q, gyro=jnp.array([0.1, 0.2, 0.4]), q=qj, qd=qd)
    ms = mstate(rc, cmd=(0.5, -0.2, 0.4), tick=10, last_action=la)
    o = np.asarray(mdp.observation(CFG, rc, rs, ms, None))
    S = mdp.OBS_SLICES
    assert o[S["yaw_rate"]] == pytest.approx([0.25 * 0.4])
    assert o[S["projected_gravity"]] == pytest.approx([math.sin(0.2), 0, -math.cos(0.2)], abs=1e-6)
    assert o[S["command"]] == pytest.approx([1.0, -0.4, 0.1], abs=1e-6)
    assert o[S["joint_pos"]] == pytest.approx(np.arange(12) * 0.01, abs=1e-6)
    assert o[S["joint_vel"]] == pytest.approx(np.asarray(qd), abs=1e-6)
    assert o[S["last_action"]] == pytest.approx(np.asarray(la), abs=1e-6)
    ph = 10 * 0.02 / 1.0
    assert o[S["clock"]] == pytest.approx(
        [math.sin(2 * math.pi * ph), math.cos(2 * math.pi * ph)], abs=1e-6
    )


def test_termination(rc) -> None:
    assert not bool(mdp.terminated(CFG, rc, standing(rc)))
    crossed = jnp.array([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]])
    cases = {
        "base_too_low": {"base_pos": jnp.array([0, 0, 0.69])},
        "tilted": {"base_quat": quat_axis_angle([1, 0, 0], 0.9)},
        "joint_limits": {"q": rc.default_q.at[3].set(rc.upper[3] + 0.1)},
        "feet_crossed": {"foot_pos": crossed},
        "non_finite": {"q": rc.default_q.at[0].set(jnp.nan)},
    }
    for reason, kw in cases.items():
        rs = standing(rc, **kw)
        assert bool(mdp.terminated(CFG, rc, rs)), reason
        fired = {k for k, v in mdp.termination_reasons(CFG, rc, rs).items() if bool(v)}
        assert reason in fired, (reason, fired)
    assert not any(bool(v) for v in mdp.termination_reasons(CFG, rc, standing(rc)).values())


def test_sole_length_is_the_mjcf_foot_box(robot: Robot, rc) -> None:
    assert rc.sole_length == pytest.approx(2 * robot.model.geom("left_foot").size[0])
    assert 0.15 < rc.sole_length < 0.3  # a humanoid's foot, not a unit slip


def test_staggered_feet_are_not_crossed_when_overlap_is_required(rc) -> None:
    # a diagonal walk's double support: the leading foot 0.40 m ahead and only 0.03 m further
    # out; side by side the same 0.03 m is a collision
    staggered = standing(rc, foot_pos=jnp.array([[0.2, 0.015, 0.0], [-0.2, -0.015, 0.0]]))
    side_by_side = standing(rc, foot_pos=jnp.array([[0.0, 0.015, 0.0], [0.0, -0.015, 0.0]]))
    gated = dataclasses.replace(CFG, feet_cross_needs_overlap=True)

    def crossed(cfg, rs) -> bool:
        return bool(mdp.termination_reasons(cfg, rc, rs)["feet_crossed"])

    def charged(cfg, rs) -> float:
        return float(
            mdp.reward_terms(cfg, rc, rs, mstate(rc), jnp.zeros(12), False)["feet_separation"]
        )

    # lateral distance alone (the default, runs before the option): both count
    assert crossed(CFG, staggered) and crossed(CFG, side_by_side)
    assert charged(CFG, staggered) < 0 and charged(CFG, side_by_side) < 0
    # soles overlapping fore-aft required: only side by side
    assert not crossed(gated, staggered) and crossed(gated, side_by_side)
    assert charged(gated, staggered) == 0.0
    assert charged(gated, side_by_side) == pytest.approx(
        W.feet_separation * (0.14 - 0.03), rel=1e-4
    )
    # the fore-aft distance is the heading frame's: turned 90 deg, the world's y is fore-aft
    turned = quat_axis_angle([0, 0, 1], math.pi / 2)
    sideways_world = standing(
        rc, base_quat=turned, foot_pos=jnp.array([[-0.015, 0.2, 0.0], [0.015, -0.2, 0.0]])
    )
    assert not crossed(gated, sideways_world) and crossed(CFG, sideways_world)
    # at a sole's length apart the soles no longer overlap
    edge = rc.sole_length / 2
    just_apart = standing(rc, foot_pos=jnp.array([[edge, 0.015, 0.0], [-edge - 1e-3, -0.015, 0.0]]))
    assert not crossed(gated, just_apart)


def test_action_to_target_clamps(rc) -> None:
    t = mdp.action_to_target(rc, jnp.ones(12))
    assert np.all(np.asarray(t) <= np.asarray(rc.upper) + 1e-7)
    assert np.allclose(mdp.action_to_target(rc, jnp.zeros(12)), rc.default_q)


def test_commands_within_ranges_with_zero_share() -> None:
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    c = np.asarray(jax.vmap(lambda k: mdp.sample_command(CFG, k))(keys))
    assert np.all(c >= np.array(CFG.cmd_lower) - 1e-6) and np.all(
        c <= np.array(CFG.cmd_upper) + 1e-6
    )
    zero = np.all(c == 0, axis=1).mean()
    assert 0.08 < zero < 0.16  # 10 % forced plus the chance all three axes were zeroed


def test_commands_at_the_ends_of_the_range() -> None:
    keys = jax.random.split(jax.random.PRNGKey(1), 8000)
    # the sampler works in float32
    lo, hi = np.float32(CFG.cmd_lower), np.float32(CFG.cmd_upper)

    def at_end(cfg: mdp.EnvConfig) -> np.ndarray:
        c = np.asarray(jax.vmap(lambda k: mdp.sample_command(cfg, k))(keys))
        assert np.all(c >= lo - 1e-6) and np.all(c <= hi + 1e-6)
        return ((c == lo) | (c == hi)).mean(axis=0)

    assert np.all(at_end(dataclasses.replace(CFG, cmd_extreme_prob=0.0)) == 0.0)
    # drawn at an end, then not zeroed by its axis or the whole-command zero
    share = at_end(dataclasses.replace(CFG, cmd_extreme_prob=0.5))
    expect = 0.5 * (1 - CFG.cmd_axis_zero_prob) * (1 - CFG.cmd_zero_prob)
    assert np.all(np.abs(share - expect) < 0.03), (share, expect)
