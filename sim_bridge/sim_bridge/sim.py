"""Pure MuJoCo physics of the REEM-C stand-in: no DDS in here.

`Sim` loads the project's MJCF, holds position targets for the 12 leg actuators (matched by
name), steps physics one control period at a time and returns sensor snapshots as plain
dataclasses. It also carries the tester's knobs: reset pose, seed, pushes, sensor noise,
command latency and drops, floor friction, and a `Variant` (sim_bridge.variant): a robot that
differs from the MJCF in masses, gains, effort limits, IMU mount and biases, encoder offsets,
latency. Everything the robot *is* (joint names and order, limits, gains, force limits, default
pose) comes from the MJCF and, where the variant changes it, from the variant; nothing is
restated here.

Determinism: for a given model, config, seed and command sequence the trajectory is identical
(MuJoCo is deterministic on one thread; every random draw comes from generators seeded by
`reset(seed)`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from sim_bridge import harness
from sim_bridge.model import MODEL_PATH, STAND_KEY
from sim_bridge.variant import Variant, set_floor_friction

FloatArray = npt.NDArray[np.float64]

#: Control period used when neither the caller, a policy contract nor the MJCF states one.
#: It is the contract's `control_period_s` of format version 1 (docs/CONTRACT.md).
DEFAULT_CONTROL_PERIOD_S = 0.02

_REQUIRED_SENSORS = (
    "imu_quat",
    "imu_gyro",
    "imu_acc",
    "imu_linvel",
    "left_foot_force",
    "right_foot_force",
    "left_foot_torque",
    "right_foot_torque",
)


class ModelError(RuntimeError):
    """The MJCF lacks something the bridge needs (named in the message)."""


class CommandRejected(ValueError):
    """A joint command that must not reach the physics. `reason` is a short stable key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class NoiseConfig:
    """Gaussian sensor noise (standard deviations); ground truth is never noisy."""

    gyro_std: float = 0.0  # rad/s
    acc_std: float = 0.0  # m/s^2
    orientation_std: float = 0.0  # rad, small random rotation applied to the IMU orientation
    joint_pos_std: float = 0.0  # rad
    joint_vel_std: float = 0.0  # rad/s
    ft_force_std: float = 0.0  # N

    def any(self) -> bool:
        return any(
            v > 0.0
            for v in (
                self.gyro_std,
                self.acc_std,
                self.orientation_std,
                self.joint_pos_std,
                self.joint_vel_std,
                self.ft_force_std,
            )
        )

    def __post_init__(self) -> None:
        for name, v in vars(self).items():
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"noise {name} must be finite and >= 0, got {v}")

    def combined(self, other: NoiseConfig) -> NoiseConfig:
        """Both noises at once (independent, so standard deviations add in quadrature)."""
        return NoiseConfig(
            *(
                math.hypot(a, b)
                for a, b in zip(vars(self).values(), vars(other).values(), strict=True)
            )
        )

    @staticmethod
    def from_variant(v: Variant) -> NoiseConfig:
        """A variant's `noise_scale` x the training noise; projected-gravity noise becomes an
        orientation noise of the same size (a small tilt moves projected gravity by its angle)."""
        n = v.noise_std()
        return NoiseConfig(
            gyro_std=n["gyro"],
            orientation_std=n["gravity"],
            joint_pos_std=n["joint_pos"],
            joint_vel_std=n["joint_vel"],
        )


#: the frames a push's force may be given in
PUSH_FRAMES = ("world", "heading")


@dataclass(frozen=True)
class Push:
    """A constant external force (and torque) on a body for a time window.

    frame "world": as given; "heading": force and torque in the base's yaw-only frame as it is
    at the push's onset (fixed for the push's duration), as scenarios give pushes.
    """

    start_s: float
    duration_s: float
    force: tuple[float, float, float]
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body: str = "base_link"
    frame: str = "world"

    def __post_init__(self) -> None:
        if self.frame not in PUSH_FRAMES:
            raise ValueError(f"push frame {self.frame!r} unknown; known {list(PUSH_FRAMES)}")

    @staticmethod
    def parse(text: str) -> Push:
        """`start:duration:fx,fy,fz[:body]`, e.g. `2.0:0.1:150,0,0`."""
        parts = text.split(":")
        if len(parts) not in (3, 4):
            raise ValueError(f"push {text!r}: expected start:duration:fx,fy,fz[:body]")
        f = tuple(float(x) for x in parts[2].split(","))
        if len(f) != 3:
            raise ValueError(f"push {text!r}: force needs 3 components")
        body = parts[3] if len(parts) == 4 else "base_link"
        return Push(float(parts[0]), float(parts[1]), (f[0], f[1], f[2]), body=body)


@dataclass(frozen=True)
class FaultConfig:
    """Command-path fault injection."""

    command_latency_s: float = 0.0  # a valid command takes effect this much later (sim time)
    command_drop_prob: float = 0.0  # probability a valid command is silently discarded

    def __post_init__(self) -> None:
        if not (math.isfinite(self.command_latency_s) and self.command_latency_s >= 0.0):
            raise ValueError(f"command_latency_s must be >= 0, got {self.command_latency_s}")
        if not (0.0 <= self.command_drop_prob <= 1.0):
            raise ValueError(f"command_drop_prob must be in [0, 1], got {self.command_drop_prob}")


@dataclass(frozen=True)
class SimConfig:
    model_path: Path = MODEL_PATH
    control_period_s: float | None = None  # None: MJCF custom numeric, else the default
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    pushes: tuple[Push, ...] = ()
    floor_friction: float | None = None  # sliding friction of every contact with the floor
    #: constant bias added to reported joint positions (encoder offset fault), by joint name;
    #: adds to the variant's `encoder_offsets`
    joint_offsets: tuple[tuple[str, float], ...] = ()
    #: the robot played (physics, IMU mount and biases, offsets, latency, noise); `noise`,
    #: `faults.command_latency_s`, `floor_friction` and `joint_offsets` add to (friction:
    #: overrides) what it says
    variant: Variant = field(default_factory=Variant)
    #: the robot hangs in a harness (sim_bridge.harness): base held where reset puts it, the
    #: lowest foot point this far (m) above the floor; None: free, standing on the floor
    harness_clearance_m: float | None = None

    def __post_init__(self) -> None:
        c = self.harness_clearance_m
        if c is not None and not (math.isfinite(c) and c >= 0.0):
            raise ValueError(f"harness clearance must be finite and >= 0 m, got {c}")


# --------------------------------------------------------------------------------------------
# sensor snapshot (plain data)


@dataclass(frozen=True)
class JointSample:
    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray  # actuator force (N m), after the actuator force limit


@dataclass(frozen=True)
class ImuSample:
    frame_id: str
    orientation_wxyz: FloatArray  # base_link orientation in world
    angular_velocity: FloatArray  # base_link frame, rad/s
    linear_acceleration: FloatArray  # base_link frame, m/s^2, includes the gravity reaction


@dataclass(frozen=True)
class WrenchSample:
    """Wrench the ground exerts on the foot, in the sole frame, about the sole origin."""

    frame_id: str
    force: FloatArray
    torque: FloatArray


@dataclass(frozen=True)
class GroundTruth:
    position: FloatArray  # base_link origin, world
    orientation_wxyz: FloatArray  # base_link in world
    linear_velocity_world: FloatArray
    angular_velocity_world: FloatArray
    linear_velocity_base: FloatArray  # expressed in base_link (the nav_msgs/Odometry convention)
    angular_velocity_base: FloatArray


@dataclass(frozen=True)
class SensorSnapshot:
    tick: int  # control ticks since reset
    time_ns: int  # sim time, integer nanoseconds (exact: physics steps x timestep)
    joints: JointSample
    imu: ImuSample
    left_foot: WrenchSample
    right_foot: WrenchSample
    ground_truth: GroundTruth

    @property
    def time_s(self) -> float:
        # integer ns / 1e9 is the double nearest the true time (ns * 1e-9 is not, 40 % of
        # the time): pushes and scenario windows switch on the same step in every player
        return self.time_ns / 1e9


@dataclass(frozen=True)
class CommandOutcome:
    applied: bool  # accepted for the physics (now, or after the configured latency)
    dropped: bool  # discarded by fault injection
    clamped: tuple[str, ...]  # joints whose target was outside the actuator range and clamped


# --------------------------------------------------------------------------------------------


def _name2id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise ModelError(f"MJCF {model_label(model)} has no {obj.name[6:].lower()} named {name!r}")
    return i


def model_label(model: mujoco.MjModel) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MODEL, 0) or "<model>"


def resolve_control_period(model: mujoco.MjModel, requested: float | None) -> tuple[float, int]:
    """(control period, physics substeps). The period must be a whole number of timesteps."""
    if requested is None:
        nid = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "control_period_s"))
        if nid >= 0:
            requested = float(model.numeric_data[model.numeric_adr[nid]])
        else:
            requested = DEFAULT_CONTROL_PERIOD_S
    dt = float(model.opt.timestep)
    substeps = round(requested / dt)
    if substeps < 1 or abs(substeps * dt - requested) > 1e-9:
        raise ModelError(
            f"control period {requested} s is not a whole number of MJCF timesteps ({dt} s)"
        )
    return requested, substeps


def quat_conj(q: FloatArray) -> FloatArray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def quat_rotate_inverse(q: FloatArray, v: FloatArray) -> FloatArray:
    """R(q)^T v."""
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=np.float64), quat_conj(q))
    return out


class Sim:
    """The REEM-C physics, stepped one control period at a time. Not thread-safe."""

    def __init__(
        self, config: SimConfig | None = None, model: mujoco.MjModel | None = None
    ) -> None:
        """`model`: the MJCF as loaded (default: `config.model_path`). A non-nominal variant
        plays a copy of it (`base_model` keeps the original for a Sim built again)."""
        self.config = config or SimConfig()
        hung = self.config.harness_clearance_m is not None
        if model is not None:
            self.base_model = model
        elif hung:
            self.base_model = harness.harness_model(self.config.model_path)
        else:
            self.base_model = mujoco.MjModel.from_xml_path(str(self.config.model_path))
        if hung and harness.harness_id(self.base_model) < 0:
            raise ModelError("a harness was asked for but the model given has no harness weld")
        self.variant = self.config.variant
        # the nominal variant leaves the model untouched (bit-identical physics to before)
        self.model = (
            self.base_model
            if self.variant.is_nominal()
            else self.variant.apply_to_model(self.base_model)
        )
        m = self.model
        self.data = mujoco.MjData(m)
        self.control_period_s, self.substeps = resolve_control_period(
            m, self.config.control_period_s
        )
        self.timestep_ns = round(float(m.opt.timestep) * 1e9)
        if abs(self.timestep_ns * 1e-9 - m.opt.timestep) > 1e-15:
            raise ModelError(f"timestep {m.opt.timestep} s is not a whole number of ns")

        # joints in actuator order (= policy order); actuator and joint share the name
        if m.nu == 0:
            raise ModelError("MJCF has no actuators")
        names: list[str] = []
        for a in range(m.nu):
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
                raise ModelError(f"actuator {a} does not drive a joint")
            j = int(m.actuator_trnid[a, 0])
            names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j))
        self.joint_names: tuple[str, ...] = tuple(names)
        self.joint_index: dict[str, int] = {n: i for i, n in enumerate(names)}
        jids = np.array([int(m.actuator_trnid[a, 0]) for a in range(m.nu)])
        self._qadr = m.jnt_qposadr[jids].copy()
        self._vadr = m.jnt_dofadr[jids].copy()
        self.joint_lower = m.jnt_range[jids, 0].copy()
        self.joint_upper = m.jnt_range[jids, 1].copy()
        self.ctrl_lower = m.actuator_ctrlrange[:, 0].copy()
        self.ctrl_upper = m.actuator_ctrlrange[:, 1].copy()

        self._key = _name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY)
        self.default_pose = m.key_qpos[self._key][self._qadr].copy()

        root = _name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")
        if m.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
            raise ModelError("joint 'root' is not a free joint")
        self._root_q = int(m.jnt_qposadr[root])
        self._root_v = int(m.jnt_dofadr[root])
        self.base_body = _name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base_link")

        self._sens: dict[str, slice] = {}
        for s in _REQUIRED_SENSORS:
            self._sens[s] = self._sensor_slice(s)
        self._effort_slices = [self._sensor_slice(f"{n}_torque") for n in self.joint_names]
        self._effort_idx = np.concatenate([np.arange(s.start, s.stop) for s in self._effort_slices])
        imu_site = _name2id(m, mujoco.mjtObj.mjOBJ_SITE, "imu")
        self.imu_frame = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[imu_site])
        self.sole_frames = {
            side: mujoco.mj_id2name(
                m,
                mujoco.mjtObj.mjOBJ_BODY,
                m.site_bodyid[_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{side}_sole")],
            )
            for side in ("left", "right")
        }
        self.total_mass = float(np.sum(m.body_mass))

        self._floor = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor"))
        if self.config.floor_friction is not None:
            self.set_floor_friction(self.config.floor_friction)

        self._joint_offset = np.zeros(m.nu)
        for name, off in (*self.variant.encoder_offsets, *self.config.joint_offsets):
            if name not in self.joint_index:
                raise ValueError(f"joint offset for unknown joint {name!r}")
            if not math.isfinite(off):
                raise ValueError(f"joint offset for {name} is not finite")
            self._joint_offset[self.joint_index[name]] += off
        v = self.variant
        self.noise = self.config.noise.combined(NoiseConfig.from_variant(v))
        # IMU mount and biases (the variant's imu_reading); skipped when there are none, so the
        # nominal readings stay bit-identical
        self._imu_variant = any(v.imu_rpy_deg) or any(v.gyro_bias) or any(v.accel_bias)
        # sensor -> target latency in physics steps: the fault's seconds (rounded up) plus the
        # variant's whole control periods
        f = self.config.faults
        self.latency_steps = math.ceil(
            f.command_latency_s * 1e9 / self.timestep_ns - 1e-9
        ) + v.latency_substeps(float(m.opt.timestep), self.control_period_s)
        self._push_bodies = [
            _name2id(m, mujoco.mjtObj.mjOBJ_BODY, p.body) for p in self.config.pushes
        ]
        self._push_world: list[tuple[FloatArray, FloatArray] | None] = [None] * len(
            self.config.pushes
        )
        self.targets = self.default_pose.copy()
        self._pending: deque[tuple[int, npt.NDArray[np.intp], FloatArray]] = deque()
        self.n_steps = 0
        self._stale = True
        self.reset()

    # ----------------------------------------------------------------------------------------

    def _sensor_slice(self, name: str) -> slice:
        sid = _name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        adr = int(self.model.sensor_adr[sid])
        return slice(adr, adr + int(self.model.sensor_dim[sid]))

    @property
    def tick(self) -> int:
        return self.n_steps // self.substeps

    @property
    def time_ns(self) -> int:
        return self.n_steps * self.timestep_ns

    @property
    def time_s(self) -> float:
        # integer ns / 1e9 is the double nearest the true time (ns * 1e-9 is not, 40 % of
        # the time): pushes and scenario windows switch on the same step in every player
        return self.time_ns / 1e9

    def set_floor_friction(self, mu: float) -> None:
        """Sliding friction of the floor and of every explicit contact pair with the floor."""
        if not (math.isfinite(mu) and mu > 0.0):
            raise ValueError(f"floor friction must be > 0, got {mu}")
        if self._floor < 0:
            raise ModelError("MJCF has no geom named 'floor'")
        set_floor_friction(self.model, mu)

    def reset(
        self,
        seed: int = 0,
        pose: Mapping[str, float] | None = None,
        base_xy: tuple[float, float] = (0.0, 0.0),
        base_yaw: float = 0.0,
        base_height: float | None = None,
    ) -> SensorSnapshot:
        """Back to the keyframe "stand", optionally with some joints overridden (by name).

        The base is lowered (or raised) so that the lowest foot-collision point touches the
        floor, unless `base_height` is given. The held targets become the reset pose.
        """
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key)
        q = self.default_pose.copy()
        if pose:
            idx, vals = self._validate(list(pose.keys()), list(pose.values()))
            out = (vals < self.joint_lower[idx]) | (vals > self.joint_upper[idx])
            if out.any():
                bad = [self.joint_names[i] for i in idx[out]]
                raise ValueError(f"reset pose outside joint limits for {bad}")
            q[idx] = vals
        d.qpos[self._qadr] = q
        d.qpos[self._root_q : self._root_q + 2] = base_xy
        quat = np.empty(4)
        mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), base_yaw)
        d.qpos[self._root_q + 3 : self._root_q + 7] = quat
        d.qvel[:] = 0.0
        clearance = self.config.harness_clearance_m
        if base_height is not None:
            d.qpos[self._root_q + 2] = base_height
        else:
            mujoco.mj_kinematics(m, d)
            d.qpos[self._root_q + 2] -= self._lowest_contact_point_z() - (clearance or 0.0)
        if clearance is not None:  # the harness holds the base where it is now
            harness.hold(
                m,
                d.qpos[self._root_q : self._root_q + 3],
                d.qpos[self._root_q + 3 : self._root_q + 7],
            )
        self.targets = q.copy()
        d.ctrl[:] = self.targets
        d.xfrc_applied[:] = 0.0
        self._pending.clear()
        self._push_world = [None] * len(self.config.pushes)
        self.n_steps = 0
        d.time = 0.0
        ss = np.random.SeedSequence(seed)
        noise_ss, fault_ss = ss.spawn(2)
        self._noise_rng = np.random.default_rng(noise_ss)
        self._fault_rng = np.random.default_rng(fault_ss)
        self.forward()
        return self.read_sensors()

    def _lowest_contact_point_z(self) -> float:
        """Lowest z of the geoms that can touch the floor (box corners or sphere bottoms)."""
        m, d = self.model, self.data
        geoms = set()
        for p in range(m.npair):
            geoms.update((int(m.pair_geom1[p]), int(m.pair_geom2[p])))
        geoms.update(int(g) for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g])
        geoms.discard(self._floor)
        zmin = math.inf
        for g in geoms:
            size = m.geom_size[g]
            R = d.geom_xmat[g].reshape(3, 3)
            c = d.geom_xpos[g]
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * size
                zmin = min(zmin, float(np.min((corners @ R.T + c)[:, 2])))
            else:  # conservative: bounding sphere
                zmin = min(zmin, float(c[2] - m.geom_rbound[g]))
        if not math.isfinite(zmin):
            raise ModelError("no geom can touch the floor")
        return zmin

    # ----------------------------------------------------------------------------------------
    # commands

    def _validate(
        self, names: Sequence[str], positions: Sequence[float]
    ) -> tuple[npt.NDArray[np.intp], FloatArray]:
        if len(names) == 0:
            raise CommandRejected("empty", "no joint names")
        if len(names) != len(positions):
            raise CommandRejected(
                "length_mismatch", f"{len(names)} names but {len(positions)} positions"
            )
        unknown = [n for n in names if n not in self.joint_index]
        if unknown:
            raise CommandRejected("unknown_joint", f"unknown joint names {unknown}")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if list(names).count(n) > 1})
            raise CommandRejected("duplicate_joint", f"joint names repeated: {dup}")
        vals = np.asarray(positions, dtype=np.float64)
        if not np.all(np.isfinite(vals)):
            bad = [n for n, v in zip(names, vals, strict=True) if not math.isfinite(v)]
            raise CommandRejected("non_finite", f"non-finite targets for {bad}")
        idx = np.array([self.joint_index[n] for n in names], dtype=np.intp)
        return idx, vals

    def validate_command(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] = (),
        efforts: Sequence[float] = (),
    ) -> tuple[npt.NDArray[np.intp], FloatArray]:
        """Check a JointState-shaped command; raise CommandRejected. Returns (indices, targets).

        velocity/effort must be empty or as long as name (they are not used: position mode).
        """
        for label, arr in (("velocities", velocities), ("efforts", efforts)):
            if len(arr) not in (0, len(names)):
                raise CommandRejected(
                    "length_mismatch", f"{len(names)} names but {len(arr)} {label}"
                )
        return self._validate(names, positions)

    def set_targets_by_name(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] = (),
        efforts: Sequence[float] = (),
    ) -> CommandOutcome:
        """Position targets by joint name; joints not named keep their last target.

        Raises CommandRejected (nothing changes) for unknown/duplicate names, non-finite values
        or mismatched lengths. Finite targets outside the actuator range are clamped to it (as
        the hardware's position controller does) and reported in `clamped`. Fault injection
        (drop, latency) applies here.
        """
        idx, vals = self.validate_command(names, positions, velocities, efforts)
        lo, hi = self.ctrl_lower[idx], self.ctrl_upper[idx]
        clipped = np.clip(vals, lo, hi)
        clamped = tuple(self.joint_names[i] for i in idx[clipped != vals])
        f = self.config.faults
        if f.command_drop_prob > 0.0 and self._fault_rng.random() < f.command_drop_prob:
            return CommandOutcome(applied=False, dropped=True, clamped=clamped)
        if self.latency_steps > 0:
            self._pending.append((self.n_steps + self.latency_steps, idx, clipped))
        else:
            self.targets[idx] = clipped
        return CommandOutcome(applied=True, dropped=False, clamped=clamped)

    # ----------------------------------------------------------------------------------------
    # stepping

    def step(self, n_physics_steps: int = 1) -> None:
        m, d = self.model, self.data
        pushes = self.config.pushes
        for _ in range(n_physics_steps):
            while self._pending and self._pending[0][0] <= self.n_steps:
                _, idx, vals = self._pending.popleft()
                self.targets[idx] = vals
            if pushes:
                t = self.time_s
                d.xfrc_applied[:] = 0.0
                for i, (p, b) in enumerate(zip(pushes, self._push_bodies, strict=True)):
                    if p.start_s <= t < p.start_s + p.duration_s:
                        fw = self._push_world[i]
                        if fw is None:  # onset: fix the frame for the whole push
                            fw = self._push_world[i] = self._push_in_world(p)
                        d.xfrc_applied[b, 0:3] += fw[0]
                        d.xfrc_applied[b, 3:6] += fw[1]
            d.ctrl[:] = self.targets
            mujoco.mj_step(m, d)
            self.n_steps += 1
        # mj_step leaves sensordata one step behind qpos/qvel; read_sensors() re-runs forward
        self._stale = n_physics_steps > 0 or self._stale

    def step_control_period(self) -> None:
        self.step(self.substeps)

    def _push_in_world(self, p: Push) -> tuple[FloatArray, FloatArray]:
        f, tq = np.asarray(p.force, dtype=np.float64), np.asarray(p.torque, dtype=np.float64)
        if p.frame == "world":
            return f, tq
        q = self.data.qpos[self._root_q + 3 : self._root_q + 7]
        yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2))
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R @ f, R @ tq

    # ----------------------------------------------------------------------------------------
    # sensors

    def forward(self) -> None:
        """Recompute derived quantities (sensors) for the current qpos/qvel/ctrl."""
        mujoco.mj_forward(self.model, self.data)
        self._stale = False

    def ensure_forward(self) -> None:
        """Bring derived quantities up to date if a step made them stale (no noise drawn)."""
        if self._stale:
            self.forward()

    def read_sensors(self) -> SensorSnapshot:
        """A consistent snapshot of the current state (sensors match qpos/qvel exactly).

        With noise configured every call draws new noise: read once per published sample.
        """
        self.ensure_forward()
        d = self.data
        sd = d.sensordata
        noise = self.noise
        rng = self._noise_rng

        pos = d.qpos[self._qadr] + self._joint_offset
        vel = d.qvel[self._vadr].copy()
        eff = sd[self._effort_idx].copy()
        quat = sd[self._sens["imu_quat"]].copy()
        quat /= np.linalg.norm(quat)
        gyro = sd[self._sens["imu_gyro"]].copy()
        acc = sd[self._sens["imu_acc"]].copy()
        if self._imu_variant:  # what an IMU mounted rotated in base_link reports, in its frame
            quat, gyro, acc = self.variant.imu_reading(quat, gyro, acc)
        # MuJoCo's force/torque sensors report what the parent exerts on the sensor body;
        # the ground's wrench on the foot is the opposite (+z up when standing).
        lf = -sd[self._sens["left_foot_force"]]
        rf = -sd[self._sens["right_foot_force"]]
        lt = -sd[self._sens["left_foot_torque"]]
        rt = -sd[self._sens["right_foot_torque"]]
        if noise.any():
            n = len(pos)
            if noise.joint_pos_std:
                pos += rng.normal(0.0, noise.joint_pos_std, n)
            if noise.joint_vel_std:
                vel += rng.normal(0.0, noise.joint_vel_std, n)
            if noise.gyro_std:
                gyro += rng.normal(0.0, noise.gyro_std, 3)
            if noise.acc_std:
                acc += rng.normal(0.0, noise.acc_std, 3)
            if noise.orientation_std:
                dq = np.empty(4)
                mujoco.mju_axisAngle2Quat(dq, *_random_axis_angle(rng, noise.orientation_std))
                quat = quat_mul(quat, dq)
            if noise.ft_force_std:
                lf = lf + rng.normal(0.0, noise.ft_force_std, 3)
                rf = rf + rng.normal(0.0, noise.ft_force_std, 3)

        bq = d.qpos[self._root_q + 3 : self._root_q + 7].copy()
        v_world = d.qvel[self._root_v : self._root_v + 3].copy()
        w_base = d.qvel[self._root_v + 3 : self._root_v + 6].copy()
        R = d.xmat[self.base_body].reshape(3, 3)
        gt = GroundTruth(
            position=d.qpos[self._root_q : self._root_q + 3].copy(),
            orientation_wxyz=bq,
            linear_velocity_world=v_world,
            angular_velocity_world=R @ w_base,
            linear_velocity_base=R.T @ v_world,
            angular_velocity_base=w_base,
        )
        return SensorSnapshot(
            tick=self.tick,
            time_ns=self.time_ns,
            joints=JointSample(self.joint_names, pos, vel, eff),
            imu=ImuSample(self.imu_frame, quat, gyro, acc),
            left_foot=WrenchSample(self.sole_frames["left"], lf.copy(), lt.copy()),
            right_foot=WrenchSample(self.sole_frames["right"], rf.copy(), rt.copy()),
            ground_truth=gt,
        )

    def contact_wrench_world(self, side: str) -> FloatArray:
        """Sum of floor contact forces on one foot (world frame force), for cross-checks."""
        self.ensure_forward()
        m, d = self.model, self.data
        body = _name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.sole_frames[side])
        total = np.zeros(3)
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if body not in (b1, b2):
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            fw = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2 (normal points geom1->geom2)
            total += fw if b2 == body else -fw
        return total


def _random_axis_angle(rng: np.random.Generator, std: float) -> tuple[FloatArray, float]:
    v = rng.normal(0.0, std, 3)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return v / angle, angle
