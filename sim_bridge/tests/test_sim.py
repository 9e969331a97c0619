"""Pure physics tests of `Sim` (no DDS)."""

import dataclasses
import random
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim_bridge.model import FEET_ONLY_PATH, MODEL_PATH, leg_joint_names, load_model
from sim_bridge.sim import (
    CommandRejected,
    FaultConfig,
    NoiseConfig,
    Push,
    Sim,
    SimConfig,
)
from sim_bridge.timing import Pacer

G = 9.81


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_model()


def fresh(model: mujoco.MjModel, **cfg) -> Sim:
    # each Sim gets its own copy: friction changes must not leak between tests
    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH)) if cfg.get("floor_friction") else model
    return Sim(SimConfig(**cfg), model=m)


def tilt(quat_wxyz: np.ndarray) -> float:
    """Angle between base z and world z."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat_wxyz)
    return float(np.arccos(np.clip(R[8], -1.0, 1.0)))


def test_model_loads_with_names_limits_and_pose_from_mjcf(model):
    sim = Sim(model=model)
    assert sim.joint_names == tuple(leg_joint_names(model))
    assert len(sim.joint_names) == 12
    assert sim.joint_names[0] == "leg_left_1_joint"
    assert sim.joint_names[-1] == "leg_right_6_joint"
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "stand")
    for i, n in enumerate(sim.joint_names):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
        assert sim.default_pose[i] == model.key_qpos[key][model.jnt_qposadr[j]]
        assert tuple(model.jnt_range[j]) == (sim.joint_lower[i], sim.joint_upper[i])
    assert sim.control_period_s == pytest.approx(0.02)
    assert sim.substeps * model.opt.timestep == pytest.approx(sim.control_period_s)
    assert sim.imu_frame == "base_link"
    assert sim.sole_frames == {"left": "left_sole_link", "right": "right_sole_link"}
    snap = sim.read_sensors()
    assert snap.tick == 0
    assert snap.time_ns == 0
    assert snap.ground_truth.position[2] == pytest.approx(0.80, abs=1e-6)


def test_control_period_must_be_whole_timesteps(model):
    with pytest.raises(Exception, match="whole number"):
        Sim(SimConfig(control_period_s=0.0123), model=model)
    assert Sim(SimConfig(control_period_s=0.01), model=model).substeps == 2


def test_stands_10s_holding_default_pose(model):
    sim = Sim(model=model)
    n = round(10.0 / sim.control_period_s)
    worst_tilt, min_z, worst_dev = 0.0, 1.0, 0.0
    for _ in range(n):
        sim.step_control_period()
        s = sim.read_sensors()
        worst_tilt = max(worst_tilt, tilt(s.ground_truth.orientation_wxyz))
        min_z = min(min_z, s.ground_truth.position[2])
        worst_dev = max(worst_dev, float(np.abs(s.joints.position - sim.default_pose).max()))
    assert s.time_ns == 10 * 10**9
    np.testing.assert_array_equal(sim.targets, sim.default_pose)  # nothing changed the targets
    assert min_z > 0.78, min_z  # did not fall or sag
    assert worst_tilt < 0.1, worst_tilt
    # the position servos' steady-state droop under gravity (kp from the MJCF)
    assert worst_dev < 0.06, worst_dev
    # stays in place (the MJCF's stance sways ~1.5 cm fore-aft and decays slowly; no walk-off)
    assert np.linalg.norm(s.ground_truth.position[:2]) < 0.05
    assert np.abs(s.ground_truth.linear_velocity_world).max() < 0.02


def test_foot_wrenches_carry_the_weight_up_in_the_sole_frame(model):
    sim = Sim(model=model)
    for _ in range(50):
        sim.step_control_period()
    s = sim.read_sensors()
    W = sim.total_mass * G
    lf, rf = s.left_foot.force, s.right_foot.force
    assert lf[2] > 0
    assert rf[2] > 0
    assert lf[2] == pytest.approx(W / 2, rel=0.02)
    assert rf[2] == pytest.approx(W / 2, rel=0.02)
    assert lf[2] + rf[2] == pytest.approx(W, rel=0.005)
    # the sensor agrees with the sum of the floor contact forces on each foot (world z)
    assert sim.contact_wrench_world("left")[2] == pytest.approx(lf[2], rel=0.01)
    assert sim.contact_wrench_world("right")[2] == pytest.approx(rf[2], rel=0.01)
    # centre of pressure under the foot: |tau_xy / F_z| within the 0.21 x 0.14 sole box
    for w in (s.left_foot, s.right_foot):
        cop = np.array([-w.torque[1], w.torque[0]]) / w.force[2]
        assert abs(cop[0]) < 0.13
        assert abs(cop[1]) < 0.09


def test_sensors_agree_with_mujoco_state(model):
    sim = Sim(model=model)
    sim.set_targets_by_name(["leg_left_4_joint"], [1.0])  # something moving
    for _ in range(5):
        sim.step_control_period()
    s = sim.read_sensors()
    m, d = sim.model, sim.data
    for i, n in enumerate(s.joints.names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        assert s.joints.position[i] == d.qpos[m.jnt_qposadr[j]]
        assert s.joints.velocity[i] == d.qvel[m.jnt_dofadr[j]]
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
        assert s.joints.effort[i] == pytest.approx(d.actuator_force[a], abs=1e-9)
    assert abs(s.joints.velocity[3]) > 0.1
    q = d.qpos[3:7] / np.linalg.norm(d.qpos[3:7])
    np.testing.assert_allclose(s.imu.orientation_wxyz, q, atol=1e-12)
    np.testing.assert_allclose(s.ground_truth.orientation_wxyz, d.qpos[3:7], atol=0)
    np.testing.assert_allclose(s.imu.angular_velocity, d.qvel[3:6], atol=1e-9)  # base frame
    np.testing.assert_allclose(s.ground_truth.position, d.qpos[0:3], atol=0)
    R = d.xmat[sim.base_body].reshape(3, 3)
    np.testing.assert_allclose(s.ground_truth.linear_velocity_base, R.T @ d.qvel[0:3], atol=1e-12)


def test_accelerometer_reads_base_acceleration_plus_gravity_reaction(model):
    sim = Sim(model=model)
    for _ in range(30):
        sim.step_control_period()
    s = sim.read_sensors()
    d = sim.data
    R = d.xmat[sim.base_body].reshape(3, 3)
    # free joint: qacc[0:3] is the world acceleration of the base origin (= the imu site)
    expected = R.T @ (d.qacc[0:3] + np.array([0.0, 0.0, G]))
    np.testing.assert_allclose(s.imu.linear_acceleration, expected, atol=1e-6)
    assert s.imu.linear_acceleration[2] == pytest.approx(G, abs=0.1)  # standing: ~ +g up


def test_reading_sensors_does_not_change_the_physics(model):
    a, b = Sim(model=model), Sim(model=model)
    for k in range(60):
        a.set_targets_by_name(["leg_right_1_joint"], [0.3 * np.sin(k / 10)])
        b.set_targets_by_name(["leg_right_1_joint"], [0.3 * np.sin(k / 10)])
        a.step_control_period()
        a.read_sensors()
        b.step_control_period()
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)


def floating(model: mujoco.MjModel | None = None, path: Path = MODEL_PATH) -> Sim:
    """The robot held in the air with gravity off, so each leg joint can move freely."""
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.gravity[:] = 0.0
    sim = Sim(model=m)
    sim.reset(base_height=1.5)
    return sim


def test_shuffled_partial_commands_move_exactly_the_named_joints():
    # the model without leg collisions: the random goals below would put one leg into the other
    # (reemc.xml stops it there, as a robot would); this test is about which joints move
    sim = floating(path=FEET_ONLY_PATH)
    rng = random.Random(3)
    names = list(sim.joint_names)
    rng.shuffle(names)
    chosen = names[:5]
    goal = {}
    for n in chosen:
        i = sim.joint_index[n]
        lo, hi = sim.joint_lower[i], sim.joint_upper[i]
        goal[n] = float(lo + (0.25 + 0.5 * rng.random()) * (hi - lo))
    out = sim.set_targets_by_name(list(goal), list(goal.values()))
    assert out.applied
    assert not out.clamped
    for _ in range(50):  # 1 s
        sim.step_control_period()
    s = sim.read_sensors()
    for i, n in enumerate(sim.joint_names):
        want = goal.get(n, sim.default_pose[i])
        assert s.joints.position[i] == pytest.approx(want, abs=0.01), n
        assert sim.targets[i] == want
    # a second partial command leaves the first one's joints alone
    sim.set_targets_by_name([chosen[0]], [sim.default_pose[sim.joint_index[chosen[0]]]])
    for _ in range(50):
        sim.step_control_period()
    s = sim.read_sensors()
    for n in chosen[1:]:
        assert s.joints.position[sim.joint_index[n]] == pytest.approx(goal[n], abs=0.01)


def test_knee_bend_command_lowers_the_standing_robot(model):
    sim = Sim(model=model)
    z0 = sim.read_sensors().ground_truth.position[2]
    d = dict(zip(sim.joint_names, sim.default_pose, strict=True))
    cmd = {}
    for side in ("right", "left"):  # hip, knee, ankle pitch: a symmetric squat, by name
        cmd[f"leg_{side}_4_joint"] = d[f"leg_{side}_4_joint"] + 0.3
        cmd[f"leg_{side}_3_joint"] = d[f"leg_{side}_3_joint"] - 0.15
        cmd[f"leg_{side}_5_joint"] = d[f"leg_{side}_5_joint"] - 0.15
    sim.set_targets_by_name(list(cmd), list(cmd.values()))
    for _ in range(100):
        sim.step_control_period()
    s = sim.read_sensors()
    assert s.ground_truth.position[2] < z0 - 0.04
    assert tilt(s.ground_truth.orientation_wxyz) < 0.15


@pytest.mark.parametrize(
    ("names", "positions", "kw", "reason"),
    [
        (["leg_left_1_joint", "arm_left_1_joint"], [0.1, 0.2], {}, "unknown_joint"),
        (["leg_left_1_joint"], [float("nan")], {}, "non_finite"),
        (["leg_left_1_joint", "leg_left_2_joint"], [0.1, float("inf")], {}, "non_finite"),
        (["leg_left_1_joint", "leg_left_2_joint"], [0.1], {}, "length_mismatch"),
        (["leg_left_1_joint"], [0.1], {"velocities": [0.0, 1.0]}, "length_mismatch"),
        (["leg_left_1_joint"], [0.1], {"efforts": [1.0, 2.0]}, "length_mismatch"),
        ([], [], {}, "empty"),
        (["leg_left_1_joint", "leg_left_1_joint"], [0.1, 0.2], {}, "duplicate_joint"),
    ],
)
def test_bad_commands_are_rejected_and_never_reach_physics(model, names, positions, kw, reason):
    sim, ref = Sim(model=model), Sim(model=model)
    before = sim.targets.copy()
    with pytest.raises(CommandRejected) as e:
        sim.set_targets_by_name(names, positions, **kw)
    assert e.value.reason == reason
    np.testing.assert_array_equal(sim.targets, before)
    for _ in range(10):
        sim.step_control_period()
        ref.step_control_period()
    np.testing.assert_array_equal(sim.data.qpos, ref.data.qpos)
    np.testing.assert_array_equal(sim.data.ctrl, ref.data.ctrl)


def test_out_of_range_targets_are_clamped_and_reported(model):
    sim = Sim(model=model)
    i = sim.joint_index["leg_left_4_joint"]
    out = sim.set_targets_by_name(["leg_left_4_joint", "leg_left_1_joint"], [-1.0, 0.1])
    assert out.applied
    assert out.clamped == ("leg_left_4_joint",)
    assert sim.targets[i] == sim.ctrl_lower[i]


def test_lockstep_determinism_same_seed_same_trajectory(model):
    cfg = dict(
        noise=NoiseConfig(gyro_std=0.01, acc_std=0.05, orientation_std=0.01, joint_pos_std=1e-3),
        faults=FaultConfig(command_latency_s=0.01, command_drop_prob=0.2),
        pushes=(Push(0.5, 0.1, (60.0, 20.0, 0.0)),),
    )

    def run(seed: int) -> np.ndarray:
        sim = Sim(SimConfig(**cfg), model=model)
        sim.reset(seed=seed)
        rows = []
        for _ in range(75):
            s = sim.read_sensors()
            # a toy controller reacting to the (noisy) sensors
            sim.set_targets_by_name(
                ["leg_left_3_joint", "leg_right_3_joint"],
                list(sim.default_pose[[2, 8]] - 0.5 * s.imu.angular_velocity[1]),
            )
            rows.append(np.concatenate([s.joints.position, s.imu.angular_velocity]))
            sim.step_control_period()
        rows.append(sim.data.qpos.copy()[:12])
        return np.concatenate(rows)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_command_latency_delays_the_target(model):
    sim = Sim(SimConfig(faults=FaultConfig(command_latency_s=0.01)), model=model)
    i = sim.joint_index["leg_left_1_joint"]
    sim.set_targets_by_name(["leg_left_1_joint"], [0.2])
    assert sim.targets[i] == 0.0
    sim.step(1)  # 5 ms
    assert sim.targets[i] == 0.0
    sim.step(1)  # 10 ms: due before the third physics step
    sim.step(1)
    assert sim.targets[i] == 0.2


def test_dropped_commands(model):
    sim = Sim(SimConfig(faults=FaultConfig(command_drop_prob=1.0)), model=model)
    out = sim.set_targets_by_name(["leg_left_1_joint"], [0.2])
    assert out.dropped
    assert not out.applied
    assert sim.targets[0] == 0.0
    half = Sim(SimConfig(faults=FaultConfig(command_drop_prob=0.5)), model=model)
    drops = sum(half.set_targets_by_name(["leg_left_1_joint"], [0.1]).dropped for _ in range(400))
    assert 150 < drops < 250


def test_push_moves_the_base(model):
    pushed = Sim(SimConfig(pushes=(Push(0.2, 0.1, (0.0, 200.0, 0.0)),)), model=model)
    still = Sim(model=model)
    for _ in range(20):
        pushed.step_control_period()
        still.step_control_period()
    vy_p = pushed.read_sensors().ground_truth.linear_velocity_world[1]
    vy_s = still.read_sensors().ground_truth.linear_velocity_world[1]
    assert vy_p > vy_s + 0.05
    assert Push.parse("2:0.1:150,0,0") == Push(2.0, 0.1, (150.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="3 components"):
        Push.parse("2:0.1:150,0")


def test_floor_friction_changes_sliding(model):
    def foot_travel(mu: float) -> float:
        sim = fresh(model, floor_friction=mu, pushes=(Push(0.0, 0.5, (60.0, 0.0, 0.0)),))
        site = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "left_sole")
        x0 = float(sim.data.site_xpos[site][0])
        for _ in range(40):
            sim.step_control_period()
        sim.read_sensors()
        return float(sim.data.site_xpos[site][0]) - x0

    assert foot_travel(0.05) > 0.1  # 60 N > 0.05 x 800 N: the feet slide
    assert abs(foot_travel(1.0)) < 0.01  # they stick


def test_noise_is_applied_only_to_sensors(model):
    quiet = Sim(model=model)
    noisy = Sim(SimConfig(noise=NoiseConfig(gyro_std=0.1, joint_pos_std=0.01)), model=model)
    a, b = quiet.read_sensors(), noisy.read_sensors()
    assert np.abs(a.imu.angular_velocity - b.imu.angular_velocity).max() > 1e-3
    assert np.abs(a.joints.position - b.joints.position).max() > 1e-4
    np.testing.assert_array_equal(a.ground_truth.position, b.ground_truth.position)
    with pytest.raises(ValueError, match="gyro_std"):
        NoiseConfig(gyro_std=-1.0)


def test_reset_with_pose_seed_and_ground_contact(model):
    sim = Sim(model=model)
    for _ in range(20):
        sim.step_control_period()
    s = sim.reset(seed=3, pose={"leg_left_4_joint": 1.2, "leg_right_4_joint": 1.2}, base_yaw=0.5)
    assert s.time_ns == 0
    assert s.tick == 0
    assert s.joints.position[sim.joint_index["leg_left_4_joint"]] == 1.2
    assert sim.targets[sim.joint_index["leg_left_4_joint"]] == 1.2  # holds the reset pose
    assert abs(sim._lowest_contact_point_z()) < 1e-9  # feet on the floor, not in it
    with pytest.raises(ValueError, match="limits"):
        sim.reset(pose={"leg_left_4_joint": -1.0})
    with pytest.raises(CommandRejected):
        sim.reset(pose={"nope": 0.0})


def test_pacer_absolute_deadlines_do_not_drift():
    t = [0.0]

    def clock() -> float:
        return t[0]

    def sleep(dt: float) -> None:
        t[0] += dt + 0.0003  # every sleep overshoots

    p = Pacer(0.005, clock=clock, sleep=sleep)
    p.start()
    for _ in range(1000):
        p.wait()
        t[0] += 0.001  # work
    assert t[0] == pytest.approx(5.0 + 0.0013, abs=1e-6)  # no accumulated overshoot
    assert p.summary().late_ticks == 0


def test_real_time_stepping_keeps_real_time_factor(model):
    """Sim + Pacer at the bridge's 5 ms chunk for 3 s: the real-time factor is 1.0 +- 0.05."""
    sim = Sim(model=model)
    pacer = Pacer(sim.control_period_s / sim.substeps)
    t0 = pacer.start()
    while sim.time_s < 3.0 - 1e-9:
        pacer.wait()
        sim.step(1)
        if sim.n_steps % sim.substeps == 0:
            sim.read_sensors()
    rtf = sim.time_s / (time.perf_counter() - t0)
    assert rtf == pytest.approx(1.0, abs=0.05)


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimConfig().floor_friction = 1.0  # type: ignore[misc]


def test_joint_offsets_bias_only_the_reported_positions(model):
    cfg = SimConfig(joint_offsets=(("leg_right_5_joint", 0.02),))
    biased, ref = Sim(cfg, model=model), Sim(model=model)
    for _ in range(10):
        biased.step_control_period()
        ref.step_control_period()
    a, b = biased.read_sensors(), ref.read_sensors()
    i = biased.joint_index["leg_right_5_joint"]
    assert a.joints.position[i] == pytest.approx(b.joints.position[i] + 0.02, abs=1e-12)
    np.testing.assert_array_equal(np.delete(a.joints.position, i), np.delete(b.joints.position, i))
    np.testing.assert_array_equal(biased.data.qpos, ref.data.qpos)  # physics untouched
    with pytest.raises(ValueError, match="unknown joint"):
        Sim(SimConfig(joint_offsets=(("nope", 0.1),)), model=model)


def test_lateness_histogram_percentiles_in_constant_memory():
    """The pacer's lateness percentiles come from 10 µs bins (an hour of wake-ups must not grow
    the bridge): within a bin of the exact percentile, the maximum exact, a late outlier kept."""
    from sim_bridge.timing import LatenessHistogram

    rng = np.random.default_rng(3)
    lags = np.concatenate([rng.exponential(200e-6, 20_000), [0.25]])  # one 250 ms stall
    h = LatenessHistogram()
    for x in lags:
        h.add(float(x))
    size = h.counts.nbytes
    for q in (0.5, 0.99):
        exact = float(np.quantile(lags, q)) * 1e3
        assert exact <= h.quantile_ms(q) <= exact + LatenessHistogram.BIN_S * 1e3 + 1e-9
    assert h.max_s == 0.25
    assert h.quantile_ms(1.0) == 250.0
    h.add(-1e-6)  # an early wake counts as on time
    assert h.n == lags.size + 1
    assert h.counts.nbytes == size
