"""One episode of an exported policy in plain MuJoCo: the contract's network, the MDP's
observation, the bridge's physics, and a robot that may differ from the model (a
`sim_bridge.variant.Variant`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from sim_bridge.model import STAND_KEY
from sim_bridge.scenario import heading_force
from sim_bridge.variant import Variant

from reemc_train import actuation, box_draw, mdp
from reemc_train.backend_native import draw_variant
from reemc_train.config import env_config_from_dict
from reemc_train.contract import Policy, load_policy
from reemc_train.evaluate.clearance import LegClearance
from reemc_train.export import REPO_ROOT
from reemc_train.robot import load_robot
from reemc_train.robot_state import StateLayout, robot_consts, robot_state_from_arrays

CMD = mdp.OBS_SLICES["command"]


@dataclass
class Push:
    """A force on the base's centre of mass, `force_xy` in the heading frame the base has when
    the push begins (so "lateral" stays lateral whatever the heading drifted to)."""

    start_s: float
    duration_s: float
    force_xy: tuple[float, float]


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    cmd: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)  # heading-frame vx, vy, world yaw rate
    base: list[list[float]] = field(default_factory=list)
    contact: list[list[bool]] = field(default_factory=list)
    stance: list[list[bool]] = field(default_factory=list)
    foot_speed: list[list[float]] = field(default_factory=list)  # sole site, horizontal
    contact_slip: list[list[float]] = field(default_factory=list)  # at the contact points
    fell: bool = False
    fall_time: float | None = None
    fall_reasons: list[str] = field(default_factory=list)
    # the per-episode draw the robot played (DR on): latency substeps, IMU mount, noise factor
    draw: dict[str, Any] = field(default_factory=dict)
    # how close the legs came, each period (`clearance.py`): the smallest left-right distance
    # (m), the pairs touching, the soles' signed sideways separation (m)
    leg_distance: list[float] = field(default_factory=list)
    legs_touching: list[int] = field(default_factory=list)
    sole_lateral: list[float] = field(default_factory=list)


def dr_latency(cfg: mdp.EnvConfig, seed: int, scenario: np.ndarray) -> int:
    """A DR-on episode's latency, drawn as training draws it: v1's independent uniform draw,
    or `mdp.latency_draw` (inner box, or the variant's scenario when the draw is a mixture)."""
    dr = cfg.dr
    if dr.uniform_latency():
        lo, hi = dr.latency_substeps
        return int(np.random.default_rng(seed).integers(lo, hi + 1))
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 11)
    return int(mdp.latency_draw(dr, key, jnp.asarray(scenario)))


def env_config_of(policy_dir: Path) -> mdp.EnvConfig:
    prov = json.loads((policy_dir / "provenance.json").read_text())
    return env_config_from_dict(prov["env_config"])


def contract_model(policy_dir: Path) -> Path:
    """The MJCF a policy's contract names (the model it was trained on)."""
    meta = json.loads((Path(policy_dir) / "policy.json").read_text())
    return REPO_ROOT / meta["mjcf"]["file"]


class Evaluator:
    """`mjcf`: the physics' model. None: the one the contract names, its hash checked (the
    policy evaluated as shipped); another file runs the policy on that robot instead (the hash
    is then not checked, and `cross_model` says so)."""

    def __init__(self, policy_dir: Path, mjcf: Path | None = None) -> None:
        own = contract_model(policy_dir)
        self.mjcf = Path(mjcf) if mjcf is not None else own
        self.cross_model = self.mjcf.resolve() != own.resolve()
        self.robot = load_robot(self.mjcf)
        self.policy: Policy = load_policy(
            policy_dir,
            list(self.robot.joint_names),
            None if self.cross_model else self.robot.mjcf_sha256,
        )
        self.clearance = LegClearance()
        # Falls are judged alike for every policy, whatever its training ended episodes on: feet
        # are crossed only while the soles overlap fore-aft (a diagonal walk's staggered feet
        # are not; `EnvConfig.feet_cross_needs_overlap`)
        self.cfg = replace(env_config_of(policy_dir), feet_cross_needs_overlap=True)
        self._check_contract()
        self.lay = StateLayout(self.robot)
        m = self.robot.model
        self.foot_geoms = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_foot")
            for side in ("left", "right")
        ]
        self._compiled: dict[mdp.EnvConfig, tuple[Any, Any, Any]] = {}

    def _check_contract(self) -> None:
        """The exported contract and the MDP rebuilt from provenance must agree."""
        c, cfg = self.policy.meta, self.cfg
        assert tuple(self.policy.joint_names) == self.robot.joint_names
        assert np.allclose(self.policy.action_scale, cfg.action_scale)
        clock = c["gait_clock"]
        assert abs(clock["cycle_s"] - cfg.clock.cycle_s) < 1e-9
        assert abs(clock["double_support_s"] - cfg.clock.double_support_s) < 1e-9
        assert abs(c["control_period_s"] - self.robot.control_period_s) < 1e-12
        assert np.allclose(c["commands"]["scale"], cfg.cmd_obs_scale)
        assert np.allclose(c["commands"]["lower"], cfg.cmd_lower)
        assert np.allclose(c["commands"]["upper"], cfg.cmd_upper)
        segs = {s["name"]: s for s in c["observation"]["segments"]}
        assert list(segs) == [n for n, _ in mdp.OBS_SEGMENTS]
        assert np.allclose(segs["yaw_rate"]["scale"], [cfg.yaw_rate_obs_scale])

    def _fns(self, cfg: mdp.EnvConfig) -> tuple[Any, Any, Any]:
        if cfg not in self._compiled:
            self._compiled[cfg] = self._compile(cfg)
        return self._compiled[cfg]

    def _compile(self, cfg: mdp.EnvConfig) -> tuple[Any, Any, Any]:
        rc = robot_consts(self.robot, cfg)
        lay = self.lay

        scale = jnp.array(cfg.cmd_obs_scale)

        @jax.jit
        def reset(
            state: jax.Array, sens: jax.Array, key: jax.Array, cmd: jax.Array, scen: jax.Array
        ):
            rs = robot_state_from_arrays(lay, state, sens)
            ms = mdp.reset_mdp(cfg, rc, rs, key, scen)._replace(command=cmd)
            return ms, mdp.observation(cfg, rc, rs, ms, None)

        @jax.jit
        def observe(state: jax.Array, sens: jax.Array, ms: mdp.MdpState):
            return mdp.observation(cfg, rc, robot_state_from_arrays(lay, state, sens), ms, None)

        @jax.jit
        def step(
            state: jax.Array,
            sens: jax.Array,
            ms: mdp.MdpState,
            action: jax.Array,
            next_cmd: jax.Array,
        ):
            rs = robot_state_from_arrays(lay, state, sens)
            out = mdp.step_mdp(cfg, rc, rs, ms, action)
            # the evaluator sets the command itself (the MDP would resample it)
            out = out._replace(
                ms=out.ms._replace(command=next_cmd), obs=out.obs.at[CMD].set(next_cmd * scale)
            )
            phase = mdp.clock_phase(cfg.clock, ms.tick + 1, rc.dt)
            vel = jnp.concatenate(
                [
                    mdp.heading_frame(rs.base_quat, rs.base_linvel),
                    mdp.quat_rotate(rs.base_quat, rs.gyro)[2:3],
                ]
            )
            extra = {
                "stance": mdp.target_stance(cfg, phase, ms.command),
                "contact": mdp.contact(rs, rc),
                "vel": vel,
                "foot_speed": jnp.linalg.norm(rs.foot_linvel[:, :2], axis=-1),
                "fell": mdp.terminated(cfg, rc, rs),
                "reasons": mdp.termination_reasons(cfg, rc, rs),
            }
            return out, extra

        return reset, step, observe

    def _observation_bias(self, variant: Variant | None) -> np.ndarray:
        """What a variant's sensor biases add to the observation: the gyro's z bias (IMU frame)
        to the yaw rate, encoder offsets to the joint angles. Exact, as the observation is linear
        in both."""
        bias = np.zeros(mdp.OBS_SIZE, np.float32)
        if variant is None:
            return bias
        bias[mdp.OBS_SLICES["yaw_rate"]] = self.cfg.yaw_rate_obs_scale * variant.gyro_bias[2]
        offsets = variant.joint_offsets()
        q = mdp.OBS_SLICES["joint_pos"]
        bias[q] = [offsets.get(n, 0.0) for n in self.robot.joint_names]
        return bias

    def contact_slip(self, m: mujoco.MjModel, d: mujoco.MjData) -> list[float]:
        """Per foot, the mean horizontal speed of the sole at its floor contact points: what
        slides. The sole site's own speed also counts the foot rolling over its toe or heel."""
        vel = np.zeros(6)
        out = []
        for g in self.foot_geoms:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, g, vel, 0)
            speeds = []
            for c in d.contact[: d.ncon]:
                if g not in (c.geom1, c.geom2):
                    continue
                v = vel[3:] + np.cross(vel[:3], c.pos - d.geom_xpos[g])
                speeds.append(float(np.hypot(v[0], v[1])))
            out.append(float(np.mean(speeds)) if speeds else 0.0)
        return out

    def run(
        self,
        command: Any,
        duration_s: float = 20.0,
        dr: bool = False,
        seed: int = 0,
        pushes: tuple[Push, ...] = (),
        frames: list[np.ndarray] | None = None,
        frame_every: int = 0,
        variant: Variant | None = None,
    ) -> Trace:
        """One episode from the standing keyframe. `command` is (vx, vy, yaw) or a function of
        time returning it. The command is written into the MDP state each tick (a fixed
        command, never resampled).

        `variant`: the robot differs from the model as the bridge would play it (physics,
        IMU mount and biases, encoder offsets, latency, sensor noise); `dr` must be off then,
        a variant is one chosen robot, not a draw."""
        assert not (dr and variant is not None), "a variant is one robot: no DR draw on top"
        noisy = variant is not None and variant.noise_scale > 0.0
        cfg = replace(
            self.cfg,
            dr=replace(self.cfg.dr, enabled=dr or noisy, push_velocity=0.0),
            cmd_resample_s=1e6,
            cmd_change_s=None,
        )
        reset, step, observe = self._fns(cfg)
        r = self.robot
        scenario = np.zeros(len(box_draw.AXES), np.float32)  # nominal: the draw follows none
        if variant is not None:
            variant.validate(r.model)
            m = variant.apply_to_model(r.model)
            lat = variant.latency_substeps(m.opt.timestep, r.control_period_s)
        elif dr:
            # as training draws an episode: the physics variant, and (a mixture) the latency,
            # IMU mount and noise at that variant's scenario, not each on its own
            m, scenario = draw_variant(r, cfg, jax.random.PRNGKey(seed))
            lat = dr_latency(cfg, seed, scenario)
        else:
            m, lat = r.model, 0
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
        mujoco.mj_forward(m, d)
        obs_bias = self._observation_bias(variant)

        def vec() -> np.ndarray:
            return np.concatenate([[0.0], d.qpos, d.qvel])

        cmd_at = command if callable(command) else (lambda _t, c=tuple(command): c)
        ms, obs = reset(
            vec(),
            d.sensordata.copy(),
            jax.random.PRNGKey(seed),
            np.asarray(cmd_at(0.0), np.float32),
            scenario,
        )
        if variant is not None:
            ms = ms._replace(
                imu_quat=jnp.asarray(variant.imu_quat(), jnp.float32),
                noise_scale=jnp.asarray(variant.noise_scale, jnp.float32),
            )
            obs = observe(vec(), d.sensordata.copy(), ms)
        obs = obs + obs_bias
        roll, pitch = mdp.roll_pitch(ms.imu_quat)
        draw = {
            "latency_substeps": lat,
            "imu_roll_deg": float(np.rad2deg(roll)),
            "imu_pitch_deg": float(np.rad2deg(pitch)),
            "noise_scale": float(ms.noise_scale),
            "scenario": np.asarray(scenario).tolist(),
        }
        history = np.tile(r.default_q, (actuation.history_depth(lat, r.control_substeps), 1))
        base_id = 1
        renderer = None
        if frames is not None:
            renderer = mujoco.Renderer(m, 360, 480)
        tr = Trace(draw=draw)
        push_world: dict[int, np.ndarray] = {}  # each push's force in the world, fixed at onset
        n = int(round(duration_s / r.control_period_s))
        for k in range(n):
            t = k * r.control_period_s
            action = self.policy.action(np.asarray(obs))
            history = actuation.push_target(history, self.policy.target(action), np)
            ctrl = actuation.substep_targets(history, lat, r.control_substeps, np)
            for j in range(r.control_substeps):
                ts = t + j * m.opt.timestep
                d.ctrl[:] = ctrl[j]
                d.xfrc_applied[base_id, :] = 0.0
                for i, p in enumerate(pushes):
                    if p.start_s <= ts < p.start_s + p.duration_s:
                        if i not in push_world:
                            push_world[i] = heading_force(d.qpos[3:7], p.force_xy)[:2]
                        d.xfrc_applied[base_id, 0:2] = push_world[i]
                mujoco.mj_step(m, d)
            cmd_now = ms.command
            out, ex = step(
                vec(),
                d.sensordata.copy(),
                ms,
                action,
                np.asarray(cmd_at(t + r.control_period_s), np.float32),
            )
            ms, obs = out.ms, out.obs + obs_bias
            ex = jax.device_get(ex)
            tr.t.append(t + r.control_period_s)
            tr.cmd.append(np.asarray(cmd_now).tolist())
            tr.vel.append(np.asarray(ex["vel"]).tolist())
            tr.base.append(d.qpos[:3].tolist())
            tr.contact.append(np.asarray(ex["contact"]).tolist())
            tr.stance.append(np.asarray(ex["stance"]).tolist())
            tr.foot_speed.append(np.asarray(ex["foot_speed"]).tolist())
            tr.contact_slip.append(self.contact_slip(m, d))
            cl = self.clearance.measure(d.qpos)
            tr.leg_distance.append(cl.min_distance_m)
            tr.legs_touching.append(cl.pairs_touching)
            tr.sole_lateral.append(cl.sole_lateral_m)
            if renderer is not None and frame_every and k % frame_every == 0:
                renderer.update_scene(d, camera="track")
                frames.append(renderer.render().copy())
            if bool(ex["fell"]):
                tr.fell, tr.fall_time = True, t + r.control_period_s
                tr.fall_reasons = [k for k, v in ex["reasons"].items() if bool(v)]
                break
        return tr
