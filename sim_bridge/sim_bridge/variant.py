"""A robot that differs from the model: one `Variant` bundles every way it may differ.

A variant is plain, frozen data (what a YAML variant file says). It becomes physics in one
place, `apply_to_model` (masses, inertias, servo gains, effort limits, floor friction), and the
rest (IMU mount and biases, encoder offsets, latency, noise) is read by whoever produces the
sensors: the bridge's `Sim` and the plain-MuJoCo evaluator, so both play the same robot.
The axes of the robustness box (`sim_bridge.box`, DESIGN.md §9) map onto it with `from_box`.

Every value is relative to the MJCF: `apply_to_model` expects the model as loaded, not one a
variant was already applied to (the scales would compound).
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from sim_bridge import box

FloatArray = npt.NDArray[np.float64]

#: the named effort-limit sets `effort_limits` may name
EFFORT_LIMIT_SETS = ("mjcf", "urdf")


class VariantError(ValueError):
    """A variant that cannot be played; the message names the field and the bad value."""


@dataclass(frozen=True)
class Variant:
    """How the robot differs from the MJCF. The defaults are the MJCF itself ("nominal")."""

    name: str = "nominal"
    #: kg added to `payload_body`'s mass at its centre of mass (a point mass there: no inertia)
    payload_kg: float = 0.0
    payload_body: str = "base_link"
    #: every body's mass and inertia
    mass_scale: float = 1.0
    #: (body, scale) on top of `mass_scale`
    body_mass_scale: tuple[tuple[str, float], ...] = ()
    #: every leg actuator's kp and kd
    kp_scale: float = 1.0
    kd_scale: float = 1.0
    #: (joint, kp factor, kd factor) on top of the scales above
    joint_gain_scale: tuple[tuple[str, float, float], ...] = ()
    #: explicit (kp, kd) for every leg joint instead of the MJCF's (e.g. PAL's 3000, 10); the
    #: scales apply on top
    gains: tuple[float, float] | None = None
    #: named limit set: "mjcf" (actuator forcerange) or "urdf" (box.URDF_EFFORT_LIMITS)
    effort_limits: str = "mjcf"
    #: per joint URDF + blend * (MJCF - URDF): 0 = URDF, 1 = MJCF; overrides `effort_limits`
    effort_blend: float | None = None
    #: on top of the set (or blend)
    effort_scale: float = 1.0
    #: the IMU frame in base_link, ROS fixed-axis roll, pitch, yaw in degrees (mount error)
    imu_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, IMU frame
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2, IMU frame
    #: (joint, rad) added to the reported positions
    encoder_offsets: tuple[tuple[str, float], ...] = ()
    #: sensor -> target latency in control periods (played at physics-step resolution)
    latency_periods: float = 0.0
    #: floor sliding friction (geom and every contact pair with it); None: the MJCF's
    friction: float | None = None
    #: sensor noise as a multiple of box.TRAINING_NOISE (gyro, gravity, joint pos, joint vel)
    noise_scale: float = 0.0

    def __post_init__(self) -> None:
        # lists (from code or plain data) become tuples, so a variant stays hashable
        for f in ("imu_rpy_deg", "gyro_bias", "accel_bias", "gains"):
            v = getattr(self, f)
            if isinstance(v, list):
                object.__setattr__(self, f, tuple(v))
        for f in ("body_mass_scale", "joint_gain_scale", "encoder_offsets"):
            v = getattr(self, f)
            if isinstance(v, Mapping):
                raise VariantError(
                    f"variant {self.name!r}: {f}: use Variant.from_dict for a mapping"
                )
            object.__setattr__(self, f, tuple(tuple(e) for e in v))
        self._check_values()

    # -- validation ----------------------------------------------------------------------------

    def _check_values(self) -> None:
        """What can be checked without a model: types, finiteness, signs, known names."""
        if not isinstance(self.name, str) or not self.name:
            raise VariantError(f"variant name must be a non-empty string, got {self.name!r}")

        def finite(field: str, v: object) -> float:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise VariantError(
                    f"variant {self.name!r}: {field} must be a finite number, got {v!r}"
                )
            return float(v)

        def positive(field: str, v: object) -> None:
            if finite(field, v) <= 0.0:
                raise VariantError(f"variant {self.name!r}: {field} must be > 0, got {v!r}")

        def non_negative(field: str, v: object) -> None:
            if finite(field, v) < 0.0:
                raise VariantError(f"variant {self.name!r}: {field} must be >= 0, got {v!r}")

        non_negative("payload_kg", self.payload_kg)
        positive("mass_scale", self.mass_scale)
        positive("kp_scale", self.kp_scale)
        positive("kd_scale", self.kd_scale)
        positive("effort_scale", self.effort_scale)
        non_negative("latency_periods", self.latency_periods)
        non_negative("noise_scale", self.noise_scale)
        for body, s in self.body_mass_scale:
            positive(f"body_mass_scale[{body}]", s)
        for entry in self.joint_gain_scale:
            if len(entry) != 3:
                raise VariantError(
                    f"variant {self.name!r}: joint_gain_scale entries are (joint, kp x, kd x), "
                    f"got {entry!r}"
                )
            positive(f"joint_gain_scale[{entry[0]}].kp", entry[1])
            positive(f"joint_gain_scale[{entry[0]}].kd", entry[2])
        if self.gains is not None:
            if len(self.gains) != 2:
                raise VariantError(f"variant {self.name!r}: gains is (kp, kd), got {self.gains!r}")
            positive("gains.kp", self.gains[0])
            non_negative("gains.kd", self.gains[1])
        if self.effort_limits not in EFFORT_LIMIT_SETS:
            raise VariantError(
                f"variant {self.name!r}: effort_limits {self.effort_limits!r} unknown; "
                f"known {list(EFFORT_LIMIT_SETS)}"
            )
        if self.effort_blend is not None:
            finite("effort_blend", self.effort_blend)
        if self.friction is not None:
            positive("friction", self.friction)
        for field in ("imu_rpy_deg", "gyro_bias", "accel_bias"):
            v = getattr(self, field)
            if len(v) != 3:
                raise VariantError(f"variant {self.name!r}: {field} needs 3 values, got {v!r}")
            for i, x in enumerate(v):
                finite(f"{field}[{i}]", x)
        for joint, off in self.encoder_offsets:
            finite(f"encoder_offsets[{joint}]", off)
        for field, names in (
            ("body_mass_scale", [b for b, _ in self.body_mass_scale]),
            ("joint_gain_scale", [j for j, *_ in self.joint_gain_scale]),
            ("encoder_offsets", [j for j, _ in self.encoder_offsets]),
        ):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise VariantError(f"variant {self.name!r}: {field} names {dup} more than once")

    def validate(self, model: mujoco.MjModel) -> None:
        """Raise VariantError if this variant names what `model` lacks or gives it bad values."""
        bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)}
        joints = _actuated_joints(model)

        def body(field: str, name: str) -> None:
            if name not in bodies or name == "world":
                raise VariantError(
                    f"variant {self.name!r}: {field} names unknown body {name!r}; known "
                    f"{sorted(bodies - {'world'})}"
                )

        def joint(field: str, name: str) -> None:
            if name not in joints:
                raise VariantError(
                    f"variant {self.name!r}: {field} names unknown (or unactuated) joint "
                    f"{name!r}; known {list(joints)}"
                )

        body("payload_body", self.payload_body)
        for b, _ in self.body_mass_scale:
            body("body_mass_scale", b)
        for j, *_ in self.joint_gain_scale:
            joint("joint_gain_scale", j)
        for j, _ in self.encoder_offsets:
            joint("encoder_offsets", j)
        limits = self._effort_limits(model)  # raises for a joint with no URDF limit
        if not np.all(limits > 0.0):
            bad = [n for n, v in zip(_actuated_joints(model), limits, strict=True) if v <= 0.0]
            raise VariantError(
                f"variant {self.name!r}: effort_blend {self.effort_blend} gives limits <= 0 "
                f"for {bad}"
            )

    # -- physics -------------------------------------------------------------------------------

    def apply_to_model(self, model: mujoco.MjModel) -> mujoco.MjModel:
        """A copy of the MJCF's `model` with this variant's masses, gains, limits and friction."""
        self.validate(model)
        m = copy.deepcopy(model)
        scale = np.full(m.nbody, self.mass_scale)
        for name, s in self.body_mass_scale:
            scale[_id(m, mujoco.mjtObj.mjOBJ_BODY, name)] *= s
        scale[0] = 1.0  # the world body
        m.body_mass[:] = model.body_mass * scale
        m.body_inertia[:] = model.body_inertia * scale[:, None]
        m.body_mass[_id(m, mujoco.mjtObj.mjOBJ_BODY, self.payload_body)] += self.payload_kg

        # position servos: force = kp (target - q) - kd qdot, i.e. gainprm[0] = kp,
        # biasprm[1] = -kp, biasprm[2] = -kd (as reemc_train's backends write them)
        kp = model.actuator_gainprm[:, 0].copy()
        kd = -model.actuator_biasprm[:, 2].copy()
        if self.gains is not None:
            kp[:], kd[:] = self.gains
        kp *= self.kp_scale
        kd *= self.kd_scale
        index = {n: i for i, n in enumerate(_actuated_joints(m))}
        for name, skp, skd in self.joint_gain_scale:
            kp[index[name]] *= skp
            kd[index[name]] *= skd
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kd

        limit = self._effort_limits(model)
        m.actuator_forcerange[:] = np.stack([-limit, limit], axis=1)
        m.actuator_forcelimited[:] = True

        if self.friction is not None:
            set_floor_friction(m, self.friction)
        # derived constants (subtree masses, inverse weights the constraint solver scales by)
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return m

    def _effort_limits(self, model: mujoco.MjModel) -> FloatArray:
        mjcf = model.actuator_forcerange[:, 1].copy()
        blend = self.effort_blend
        if blend is None:
            blend = 0.0 if self.effort_limits == "urdf" else 1.0
        if blend == 1.0:
            limit = mjcf
        else:
            try:
                urdf = np.array([box.urdf_effort_limit(n) for n in _actuated_joints(model)])
            except ValueError as e:
                raise VariantError(f"variant {self.name!r}: effort limits: {e}") from None
            limit = urdf + blend * (mjcf - urdf)
        return limit * self.effort_scale

    # -- sensors and timing --------------------------------------------------------------------

    def imu_quat(self) -> FloatArray:
        """w x y z of the IMU frame in base_link: R = Rz(yaw) Ry(pitch) Rx(roll) (ROS rpy)."""
        r, p, y = (math.radians(a) / 2.0 for a in self.imu_rpy_deg)
        cr, sr, cp, sp, cy, sy = (
            math.cos(r),
            math.sin(r),
            math.cos(p),
            math.sin(p),
            math.cos(y),
            math.sin(y),
        )
        return np.array(
            [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
        )

    def imu_reading(
        self, quat_wxyz: FloatArray, gyro: FloatArray, acc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """What this variant's IMU reports, from the base_link frame's orientation in the world
        and gyro / accelerometer in base_link: orientation q_base ⊗ q_mount, the vectors in the
        IMU frame (R_mount^T v) plus the biases. (policy_node's `imu_mount` undoes exactly this
        mount.) Noise is the caller's, on top."""
        mount = self.imu_quat()
        q = np.empty(4)
        mujoco.mju_mulQuat(q, np.asarray(quat_wxyz, dtype=np.float64), mount)
        inv = np.array([mount[0], -mount[1], -mount[2], -mount[3]])
        g, a = np.empty(3), np.empty(3)
        mujoco.mju_rotVecQuat(g, np.asarray(gyro, dtype=np.float64), inv)
        mujoco.mju_rotVecQuat(a, np.asarray(acc, dtype=np.float64), inv)
        return q, g + np.asarray(self.gyro_bias), a + np.asarray(self.accel_bias)

    def latency_substeps(self, timestep_s: float, control_period_s: float) -> int:
        """The latency in physics steps: round(latency_periods * period / timestep)."""
        return round(self.latency_periods * control_period_s / timestep_s)

    def noise_std(self) -> dict[str, float]:
        """Standard deviations of box.TRAINING_NOISE's keys at this variant's `noise_scale`."""
        return {k: self.noise_scale * v for k, v in box.TRAINING_NOISE.items()}

    def joint_offsets(self) -> dict[str, float]:
        return dict(self.encoder_offsets)

    # -- files ---------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain data (YAML / JSON): per-name tables as mappings, tuples as lists."""
        d = asdict(self)
        d["body_mass_scale"] = dict(self.body_mass_scale)
        d["joint_gain_scale"] = {j: [kp, kd] for j, kp, kd in self.joint_gain_scale}
        d["encoder_offsets"] = dict(self.encoder_offsets)
        for k in ("imu_rpy_deg", "gyro_bias", "accel_bias"):
            d[k] = list(d[k])
        if self.gains is not None:
            d["gains"] = list(self.gains)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def is_nominal(self) -> bool:
        """Whether this plays the MJCF unchanged (whatever its name)."""
        return self == Variant(name=self.name)

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Variant:
        """From plain data as `to_dict` writes it (pair tables also as lists of pairs)."""
        if not isinstance(d, Mapping):
            raise VariantError(f"a variant is a mapping of fields, got {type(d).__name__}")
        name = d.get("name", "nominal")
        known = {f.name for f in fields(Variant)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise VariantError(f"variant {name!r}: unknown key(s) {unknown}; known {sorted(known)}")
        kw: dict[str, Any] = {}
        for key, v in d.items():
            try:
                kw[key] = _FIELD_PARSERS.get(key, _identity)(v)
            except (TypeError, ValueError) as e:
                if isinstance(e, VariantError):
                    raise
                raise VariantError(f"variant {name!r}: {key}: {v!r}: {e}") from None
        return Variant(**kw)

    @staticmethod
    def load(path: str | Path) -> Variant:
        """A YAML variant file (one mapping of fields); its name defaults to the file's stem."""
        import yaml

        p = Path(path)
        try:
            d = yaml.safe_load(p.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise VariantError(f"variant file {p}: {e}") from None
        if d is None:
            d = {}
        if not isinstance(d, Mapping):
            raise VariantError(f"variant file {p}: expected a mapping of fields")
        d = dict(d)
        d.setdefault("name", p.stem)
        try:
            return Variant.from_dict(d)
        except VariantError as e:
            raise VariantError(f"variant file {p}: {e}") from None

    @staticmethod
    def from_box(
        name: str | None = None, model_mass: float | None = None, **axes: float
    ) -> Variant:
        """A point of the robustness box: each keyword one of box.AXES by name.

        Axes not given stay at the model (not at the box's nominal: `noise_scale` is 1 there,
        0 here). `mass_kg` below the model's mass scales every body by m / M; above it the
        difference is a payload on base_link. `model_mass` defaults to the project's MJCF.
        """
        unknown = sorted(set(axes) - set(box.AXIS))
        if unknown:
            raise VariantError(f"unknown box axis {unknown}; known {list(box.AXIS)}")
        kw: dict[str, Any] = {}
        for k, v in axes.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise VariantError(f"box axis {k} must be a finite number, got {v!r}")
        if "mass_kg" in axes:
            total = float(axes["mass_kg"])
            if model_mass is None:
                from sim_bridge.model import MODEL_PATH

                model_mass = float(np.sum(mujoco.MjModel.from_xml_path(str(MODEL_PATH)).body_mass))
            if total <= 0.0:
                raise VariantError(f"box axis mass_kg must be > 0, got {total}")
            if total < model_mass:
                kw["mass_scale"] = total / model_mass
            else:
                kw["payload_kg"] = total - model_mass
        for k in ("latency_periods", "kp_scale", "kd_scale", "effort_blend", "friction"):
            if k in axes:
                kw[k] = float(axes[k])
        if "noise_scale" in axes:
            kw["noise_scale"] = float(axes["noise_scale"])
        if "imu_roll_deg" in axes or "imu_pitch_deg" in axes:
            kw["imu_rpy_deg"] = (
                float(axes.get("imu_roll_deg", 0.0)),
                float(axes.get("imu_pitch_deg", 0.0)),
                0.0,
            )
        if "encoder_offset_rad" in axes and axes["encoder_offset_rad"] != 0.0:
            # every leg joint reads its angle shifted alike (the box's worst case: one sign)
            off = float(axes["encoder_offset_rad"])
            kw["encoder_offsets"] = tuple((j, off) for j in _leg_joints())
        if name is None:
            name = "+".join(f"{k}={axes[k]:g}" for k in sorted(axes)) or "nominal"
        return Variant(name=name, **kw)


# --------------------------------------------------------------------------------------------
# helpers


@functools.cache
def _leg_joints() -> tuple[str, ...]:
    """The MJCF's actuated joints, in actuator order."""
    from sim_bridge.model import MODEL_PATH, leg_joint_names, load_model

    return tuple(leg_joint_names(load_model(MODEL_PATH)))


def set_floor_friction(model: mujoco.MjModel, mu: float) -> None:
    """Sliding friction of the geom 'floor' and of every explicit contact pair with it."""
    floor = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"))
    if floor < 0:
        raise VariantError("the model has no geom named 'floor' (friction)")
    model.geom_friction[floor, 0] = mu
    for p in range(model.npair):
        if floor in (model.pair_geom1[p], model.pair_geom2[p]):
            model.pair_friction[p, 0:2] = mu


def _actuated_joints(model: mujoco.MjModel) -> list[str]:
    """Joint names in actuator order (= policy order)."""
    return [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[a, 0]))
        for a in range(model.nu)
    ]


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise VariantError(f"the model has no {obj.name[6:].lower()} named {name!r}")
    return i


def _identity(v: Any) -> Any:
    return v


def _number(v: Any) -> float:
    # YAML gives ints and floats; strings such as "1e3" are accepted, "abc" is not
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise ValueError("expected a number")
    return float(v)


def _optional_number(v: Any) -> float | None:
    return None if v is None else _number(v)


def _vec3(v: Any) -> tuple[float, float, float]:
    if isinstance(v, str):
        v = v.split(",")
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise ValueError("expected 3 numbers")
    return (_number(v[0]), _number(v[1]), _number(v[2]))


def _pairs(v: Any) -> tuple[tuple[str, float], ...]:
    items = v.items() if isinstance(v, Mapping) else v
    out = []
    for item in items or ():
        if not isinstance(item, list | tuple) or len(item) != 2:
            raise ValueError("expected name: value entries")
        out.append((str(item[0]), _number(item[1])))
    return tuple(out)


def _gain_triples(v: Any) -> tuple[tuple[str, float, float], ...]:
    if isinstance(v, Mapping):
        items = [(k, *(val if isinstance(val, list | tuple) else [val])) for k, val in v.items()]
    else:
        items = list(v or ())
    out = []
    for item in items:
        if not isinstance(item, list | tuple) or len(item) != 3:
            raise ValueError("expected joint: [kp factor, kd factor] entries")
        out.append((str(item[0]), _number(item[1]), _number(item[2])))
    return tuple(out)


def _gains(v: Any) -> tuple[float, float] | None:
    if v is None:
        return None
    if isinstance(v, str):
        v = v.split(",")
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise ValueError("expected [kp, kd]")
    return (_number(v[0]), _number(v[1]))


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError("expected a string")
    return v


_FIELD_PARSERS = {
    "name": _string,
    "payload_kg": _number,
    "payload_body": _string,
    "mass_scale": _number,
    "body_mass_scale": _pairs,
    "kp_scale": _number,
    "kd_scale": _number,
    "joint_gain_scale": _gain_triples,
    "gains": _gains,
    "effort_limits": _string,
    "effort_blend": _optional_number,
    "effort_scale": _number,
    "imu_rpy_deg": _vec3,
    "gyro_bias": _vec3,
    "accel_bias": _vec3,
    "encoder_offsets": _pairs,
    "latency_periods": _number,
    "friction": _optional_number,
    "noise_scale": _number,
}
