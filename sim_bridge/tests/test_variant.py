"""A robot that differs from the MJCF (`sim_bridge.variant`), played by `Sim` (no DDS).

Each option is checked for the physics it should change, by the quantity it should change.
"""

import math

import mujoco
import numpy as np
import pytest

from sim_bridge import box
from sim_bridge.model import MODEL_PATH
from sim_bridge.sim import FaultConfig, NoiseConfig, Push, Sim, SimConfig
from sim_bridge.variant import Variant, VariantError


def load() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODEL_PATH))


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load()


def sim_of(model: mujoco.MjModel, **variant) -> Sim:
    return Sim(SimConfig(variant=Variant(**variant)), model=model)


def projected_gravity(quat_wxyz: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    q = np.asarray(quat_wxyz, dtype=np.float64)
    mujoco.mju_rotVecQuat(out, np.array([0.0, 0.0, -1.0]), np.array([q[0], -q[1], -q[2], -q[3]]))
    return out


# --------------------------------------------------------------------------------------------
# physics


def test_nominal_variant_leaves_the_model_untouched(model):
    sim = sim_of(model)
    assert sim.model is model
    assert sim.latency_steps == 0
    assert not sim.noise.any()


def test_payload_changes_total_mass_by_exactly_that(model):
    base = Sim(model=model).total_mass
    sim = sim_of(model, payload_kg=10.0)
    assert sim.total_mass == pytest.approx(base + 10.0, abs=1e-9)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
    assert sim.model.body_mass[b] == pytest.approx(model.body_mass[b] + 10.0, abs=1e-12)
    # a point mass at the COM: inertia and COM unchanged; the MJCF's model is not modified
    assert np.array_equal(sim.model.body_inertia, model.body_inertia)
    assert np.array_equal(sim.model.body_ipos, model.body_ipos)
    assert Sim(model=model).total_mass == base
    # on another body
    knee = sim_of(model, payload_kg=2.0, payload_body="leg_left_4_link")
    k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "leg_left_4_link")
    assert knee.model.body_mass[k] == pytest.approx(model.body_mass[k] + 2.0)


def test_mass_scales_every_body_and_named_bodies_on_top(model):
    base = float(np.sum(model.body_mass))
    sim = sim_of(model, mass_scale=0.9, body_mass_scale=(("base_link", 2.0),))
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
    expect = 0.9 * base + 0.9 * model.body_mass[b]
    assert sim.total_mass == pytest.approx(expect, rel=1e-12)
    assert np.allclose(sim.model.body_inertia[b], 1.8 * model.body_inertia[b])
    assert np.allclose(sim.model.body_inertia[2], 0.9 * model.body_inertia[2])


def test_from_box_mass_below_scales_and_above_adds_a_payload(model):
    base = float(np.sum(model.body_mass))
    light = Variant.from_box(mass_kg=box.URDF_TOTAL_MASS_KG, model_mass=base)
    heavy = Variant.from_box(mass_kg=base + 15.0, model_mass=base)
    assert light.mass_scale < 1.0
    assert light.payload_kg == 0.0
    assert heavy.payload_kg == pytest.approx(15.0)
    assert heavy.mass_scale == 1.0
    assert Sim(SimConfig(variant=light), model=model).total_mass == pytest.approx(
        box.URDF_TOTAL_MASS_KG
    )
    assert Sim(SimConfig(variant=heavy), model=model).total_mass == pytest.approx(base + 15.0)
    v = Variant.from_box(
        "corner", model_mass=base, latency_periods=2, kp_scale=0.6, imu_roll_deg=3, friction=0.3
    )
    assert (v.name, v.latency_periods, v.kp_scale, v.imu_rpy_deg, v.friction) == (
        "corner",
        2.0,
        0.6,
        (3.0, 0.0, 0.0),
        0.3,
    )
    with pytest.raises(VariantError, match=r"unknown box axis.*'payload'"):
        Variant.from_box(payload=3)


def test_imu_roll_mount_of_3_degrees_shows_as_3_degrees_in_projected_gravity(model):
    level = Sim(model=model).read_sensors()
    mounted = sim_of(model, imu_rpy_deg=(3.0, 0.0, 0.0)).read_sensors()
    g0 = projected_gravity(level.imu.orientation_wxyz)
    g1 = projected_gravity(mounted.imu.orientation_wxyz)
    roll = lambda g: math.degrees(math.atan2(-g[1], -g[2]))  # noqa: E731
    assert roll(g1) - roll(g0) == pytest.approx(3.0, abs=1e-9)
    angle = math.degrees(math.acos(np.clip(g0 @ g1, -1.0, 1.0)))
    assert angle == pytest.approx(3.0, abs=1e-6)
    # the accelerometer and gyro are in the same (mounted) frame
    mount = Variant(imu_rpy_deg=(3.0, 0.0, 0.0)).imu_quat()
    inv = np.array([mount[0], -mount[1], -mount[2], -mount[3]])
    for a0, a1 in (
        (level.imu.linear_acceleration, mounted.imu.linear_acceleration),
        (level.imu.angular_velocity, mounted.imu.angular_velocity),
    ):
        expect = np.empty(3)
        mujoco.mju_rotVecQuat(expect, a0, inv)
        assert np.allclose(a1, expect, atol=1e-12)
    # the physics did not change: only what the IMU reports
    assert np.array_equal(
        level.ground_truth.orientation_wxyz, mounted.ground_truth.orientation_wxyz
    )
    pitch = sim_of(model, imu_rpy_deg=(0.0, -2.0, 0.0)).read_sensors()
    g2 = projected_gravity(pitch.imu.orientation_wxyz)
    assert math.degrees(math.atan2(g2[0], -g2[2])) - math.degrees(
        math.atan2(g0[0], -g0[2])
    ) == pytest.approx(-2.0, abs=1e-6)


def test_imu_quat_is_ros_fixed_axis_rpy():
    v = Variant(imu_rpy_deg=(10.0, 20.0, 30.0))
    q = v.imu_quat()
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    r, p, y = np.radians([10.0, 20.0, 30.0])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    assert np.allclose(R.reshape(3, 3), Rz @ Ry @ Rx)


def test_gyro_and_accel_biases_in_the_imu_frame(model):
    a = Sim(model=model).read_sensors()
    b = sim_of(model, gyro_bias=(0.01, -0.02, 0.03), accel_bias=(0.1, 0.2, -0.3)).read_sensors()
    assert np.allclose(b.imu.angular_velocity - a.imu.angular_velocity, [0.01, -0.02, 0.03])
    assert np.allclose(b.imu.linear_acceleration - a.imu.linear_acceleration, [0.1, 0.2, -0.3])
    assert np.array_equal(a.imu.orientation_wxyz, b.imu.orientation_wxyz)


def _knee_error_under_load(kp_scale: float, torque: float) -> float:
    """Steady-state knee error with a known torque on it: no gravity, robot floating, so the
    servo alone holds the joint against `torque` (static: kp * error = torque)."""
    m = load()
    m.opt.gravity[:] = 0.0
    sim = Sim(SimConfig(variant=Variant(kp_scale=kp_scale)), model=m)
    sim.reset(base_height=3.0)
    i = sim.joint_index["leg_left_4_joint"]
    dof = int(
        sim.model.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "leg_left_4_joint")]
    )
    sim.data.qfrc_applied[dof] = torque
    for _ in range(150):  # 3 s
        sim.step_control_period()
    q = sim.read_sensors().joints.position[i]
    return float(sim.targets[i] - q)


def test_kp_scale_changes_the_steady_state_error_under_a_known_load_as_one_over_kp(model):
    kp = float(model.actuator_gainprm[sim_of(model).joint_index["leg_left_4_joint"], 0])
    e1 = _knee_error_under_load(1.0, -30.0)
    e06 = _knee_error_under_load(0.6, -30.0)
    assert e1 == pytest.approx(30.0 / kp, rel=1e-3)
    assert e06 == pytest.approx(30.0 / (0.6 * kp), rel=1e-3)
    assert e06 / e1 == pytest.approx(1.0 / 0.6, rel=1e-3)


def test_gains_explicit_scaled_and_per_joint(model):
    sim = sim_of(
        model,
        gains=(box.PAL_KP, box.PAL_KD),
        kd_scale=2.0,
        joint_gain_scale=(("leg_right_4_joint", 0.5, 1.0),),
    )
    m = sim.model
    k = sim.joint_index["leg_right_4_joint"]
    assert m.actuator_gainprm[0, 0] == 3000.0
    assert m.actuator_biasprm[0, 1] == -3000.0
    assert m.actuator_biasprm[0, 2] == -20.0
    assert m.actuator_gainprm[k, 0] == 1500.0
    assert m.actuator_biasprm[k, 1] == -1500.0
    s = sim_of(model, kp_scale=1.5, kd_scale=0.6).model
    assert np.allclose(s.actuator_gainprm[:, 0], 1.5 * model.actuator_gainprm[:, 0])
    assert np.allclose(s.actuator_biasprm[:, 2], 0.6 * model.actuator_biasprm[:, 2])


def _first_step_efforts(sim: Sim) -> np.ndarray:
    # every target at the far end of its range: the servo saturates on the first step
    far = np.where(sim.default_pose - sim.ctrl_lower > sim.ctrl_upper - sim.default_pose, 0, 1)
    targets = np.where(far == 0, sim.ctrl_lower, sim.ctrl_upper)
    sim.set_targets_by_name(list(sim.joint_names), targets.tolist())
    sim.step(1)
    return np.abs(sim.read_sensors().joints.effort)


def test_effort_limits_urdf_clip_at_the_urdf_values(model):
    urdf = np.array([box.urdf_effort_limit(n) for n in Sim(model=model).joint_names])
    assert np.allclose(_first_step_efforts(sim_of(model, effort_limits="urdf")), urdf)
    mjcf = model.actuator_forcerange[:, 1]
    assert np.allclose(_first_step_efforts(Sim(model=load())), mjcf)
    half = sim_of(model, effort_blend=0.5, effort_scale=0.9).model.actuator_forcerange[:, 1]
    assert np.allclose(half, 0.9 * (urdf + 0.5 * (mjcf - urdf)))
    # the blend overrides the named set
    assert np.allclose(
        sim_of(model, effort_limits="urdf", effort_blend=1.0).model.actuator_forcerange[:, 1], mjcf
    )


def test_latency_of_one_period_delays_a_target_by_exactly_one_period(model):
    late = sim_of(model, latency_periods=1.0)
    now = Sim(model=model)
    assert late.latency_steps == late.substeps
    cmd = (["leg_left_1_joint", "leg_right_4_joint"], [0.2, 0.8])
    late.set_targets_by_name(*cmd)  # at tick 0
    for k in range(30):
        if k == 1:
            now.set_targets_by_name(*cmd)  # the same target one period later, no latency
        if k == 0:
            i = late.joint_index["leg_left_1_joint"]
            assert late.targets[i] == 0.0
        late.step_control_period()
        now.step_control_period()
        if k >= 1:
            assert np.array_equal(late.data.qpos, now.data.qpos), k
    assert sim_of(model, latency_periods=2.0).latency_steps == 2 * late.substeps
    # the variant's periods add to the old option's seconds
    both = Sim(
        SimConfig(
            variant=Variant(latency_periods=1.0), faults=FaultConfig(command_latency_s=0.005)
        ),
        model=model,
    )
    assert both.latency_steps == late.substeps + 1
    assert Variant(latency_periods=0.5).latency_substeps(0.005, 0.02) == 2


def test_friction_sets_floor_and_contact_pairs():
    m = load()
    sim = Sim(SimConfig(variant=Variant(friction=0.3)), model=m)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert sim.model.geom_friction[floor, 0] == 0.3
    with_floor = [p for p in range(m.npair) if floor in (m.pair_geom1[p], m.pair_geom2[p])]
    assert len(with_floor) == 8  # both feet, knees, thighs, the base and the torso
    assert np.all(sim.model.pair_friction[with_floor, 0:2] == 0.3)
    others = [p for p in range(m.npair) if p not in with_floor]  # leg on leg: untouched
    assert np.all(sim.model.pair_friction[others] == m.pair_friction[others])
    assert m.geom_friction[floor, 0] == 1.0  # the caller's model is untouched

    def foot_travel(mu: float) -> float:
        s = Sim(
            SimConfig(variant=Variant(friction=mu), pushes=(Push(0.0, 0.5, (60.0, 0.0, 0.0)),)),
            model=m,
        )
        site = mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_SITE, "left_sole")
        x0 = float(s.data.site_xpos[site][0])
        for _ in range(40):
            s.step_control_period()
        s.read_sensors()
        return float(s.data.site_xpos[site][0]) - x0

    assert foot_travel(0.05) > 0.1
    assert abs(foot_travel(1.0)) < 0.01


def test_encoder_offsets_fold_into_the_variant_and_add_to_the_old_option(model):
    a = Sim(model=model).read_sensors()
    v = Variant(encoder_offsets=(("leg_left_3_joint", 0.02),))
    b = Sim(SimConfig(variant=v), model=model).read_sensors()
    c = Sim(
        SimConfig(variant=v, joint_offsets=(("leg_left_3_joint", 0.01),)), model=model
    ).read_sensors()
    i = a.joints.names.index("leg_left_3_joint")
    assert b.joints.position[i] - a.joints.position[i] == pytest.approx(0.02)
    assert c.joints.position[i] - a.joints.position[i] == pytest.approx(0.03)
    assert np.array_equal(np.delete(a.joints.position, i), np.delete(b.joints.position, i))


def test_noise_scale_is_times_the_training_noise(model):
    n = sim_of(model, noise_scale=2.0).noise
    t = box.TRAINING_NOISE
    assert (n.gyro_std, n.orientation_std, n.joint_pos_std, n.joint_vel_std) == pytest.approx(
        (2 * t["gyro"], 2 * t["gravity"], 2 * t["joint_pos"], 2 * t["joint_vel"])
    )
    both = Sim(
        SimConfig(variant=Variant(noise_scale=1.0), noise=NoiseConfig(gyro_std=0.05)), model=model
    ).noise
    assert both.gyro_std == pytest.approx(math.hypot(0.05, t["gyro"]))
    # seeded: the same noise twice
    a, b = sim_of(model, noise_scale=1.0), sim_of(model, noise_scale=1.0)
    assert np.array_equal(a.read_sensors().joints.position, b.read_sensors().joints.position)


def test_heading_frame_push_turns_with_the_base_at_onset(model):
    p = Push(0.0, 0.2, (100.0, 0.0, 0.0), frame="heading")
    sim = Sim(SimConfig(pushes=(p,)), model=model)
    sim.reset(base_yaw=math.pi / 2)
    sim.step(1)
    assert np.allclose(sim.data.xfrc_applied[sim.base_body, 0:3], [0.0, 100.0, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match="frame"):
        Push(0.0, 0.1, (1.0, 0.0, 0.0), frame="base")


# --------------------------------------------------------------------------------------------
# files and validation


def test_round_trip_through_dict_json_and_yaml(tmp_path):
    v = Variant(
        name="lab",
        payload_kg=5.0,
        body_mass_scale=(("leg_left_4_link", 1.1),),
        joint_gain_scale=(("leg_left_4_joint", 0.8, 1.2),),
        gains=(3000.0, 10.0),
        effort_limits="urdf",
        imu_rpy_deg=(1.0, -2.0, 0.0),
        gyro_bias=(0.0, 0.001, 0.0),
        encoder_offsets=(("leg_right_2_joint", -0.01),),
        latency_periods=2.0,
        friction=0.5,
        noise_scale=1.5,
    )
    assert Variant.from_dict(v.to_dict()) == v
    import json

    import yaml

    assert Variant.from_dict(json.loads(v.to_json())) == v
    f = tmp_path / "lab.yaml"
    f.write_text(yaml.safe_dump({k: x for k, x in v.to_dict().items() if k != "name"}))
    assert Variant.load(f) == v  # the name defaults to the file's stem
    f.write_text("payload_kg: 3\nimu_rpy_deg: [0, 3, 0]\n")
    assert Variant.load(f) == Variant(name="lab", payload_kg=3.0, imu_rpy_deg=(0.0, 3.0, 0.0))


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"payload_body": "torso_link"}, "payload_body names unknown body 'torso_link'"),
        ({"body_mass_scale": {"arm": 1.1}}, "body_mass_scale names unknown body 'arm'"),
        ({"joint_gain_scale": {"knee": [1, 1]}}, "joint_gain_scale names unknown.*'knee'"),
        ({"encoder_offsets": {"leg_left_7_joint": 0.1}}, "encoder_offsets.*'leg_left_7_joint'"),
        ({"payload_kg": -2}, "payload_kg must be >= 0, got -2"),
        ({"mass_scale": -1.0}, "mass_scale must be > 0"),
        ({"body_mass_scale": {"base_link": 0}}, r"body_mass_scale\[base_link\] must be > 0"),
        ({"kp_scale": float("nan")}, "kp_scale must be a finite number, got nan"),
        ({"gyro_bias": [0, float("inf"), 0]}, r"gyro_bias\[1\] must be a finite number"),
        ({"latency_periods": -1}, "latency_periods must be >= 0"),
        ({"effort_limits": "pal"}, "effort_limits 'pal' unknown"),
        ({"effort_blend": -1.0}, "effort_blend -1.0 gives limits <= 0"),
        ({"imu_rpy_deg": [1, 2]}, "imu_rpy_deg.*expected 3 numbers"),
        ({"kp": 1.2}, r"unknown key\(s\) \['kp'\]"),
        ({"kp_scale": "fast"}, "kp_scale"),
        ({"friction": 0}, "friction must be > 0"),
    ],
)
def test_bad_variants_are_refused_naming_the_field(model, fields, match):
    with pytest.raises(VariantError, match=match):
        Variant.from_dict({"name": "bad", **fields}).validate(model)


def test_variant_file_errors_name_the_file_and_field(tmp_path, model):
    f = tmp_path / "broken.yaml"
    f.write_text("payload_kg: .nan\n")
    with pytest.raises(VariantError, match=r"broken.yaml.*payload_kg must be a finite number"):
        Variant.load(f)
    f.write_text("payload_kg: 1\nkp_scael: 0.6\n")
    with pytest.raises(VariantError, match=r"broken.yaml.*unknown key.*kp_scael"):
        Variant.load(f)
    f.write_text("- 1\n- 2\n")
    with pytest.raises(VariantError, match="expected a mapping"):
        Variant.load(f)
    # apply_to_model validates too: a Sim never plays a variant its model lacks names for
    with pytest.raises(VariantError, match="unknown body"):
        Sim(SimConfig(variant=Variant(payload_body="head_link")), model=model)


def test_shipped_variant_files_load_and_validate(model):
    files = sorted((MODEL_PATH.parent.parent / "variants").glob("*.yaml"))
    assert [f.stem for f in files] == ["lab_example", "pal_gains", "urdf_robot"]
    for f in files:
        v = Variant.load(f)
        v.validate(model)
        assert not v.is_nominal(), f
    urdf = Variant.load(files[2])
    assert Sim(SimConfig(variant=urdf), model=model).total_mass == pytest.approx(
        box.URDF_TOTAL_MASS_KG, abs=0.01
    )
