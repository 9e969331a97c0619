"""Facts about the robot, derived from the MJCF (never restated by hand)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from sim_bridge.box import urdf_effort_limit
from sim_bridge.model import MODEL_PATH, STAND_KEY, leg_joint_names, load_model, model_sha256


@dataclass(frozen=True)
class Robot:
    model: mujoco.MjModel
    joint_names: tuple[str, ...]  # policy order = actuator order
    qpos_adr: np.ndarray  # (12,) index of each joint in qpos
    qvel_adr: np.ndarray  # (12,) index of each joint in qvel
    lower: np.ndarray
    upper: np.ndarray
    default_q: np.ndarray  # keyframe "stand"
    init_qpos: np.ndarray  # full keyframe qpos
    kp: np.ndarray
    kd: np.ndarray
    effort_limit: np.ndarray
    urdf_effort_limit: np.ndarray  # the URDF's (the robustness box's lower end)
    mass: float
    # length of a foot's collision box (reemc.xml's `left_foot`, `right_foot`), heel to toe
    sole_length: float
    sensor: dict[str, slice]  # sensor name -> slice of sensordata
    mjcf_sha256: str
    control_substeps: int
    control_period_s: float

    @property
    def nu(self) -> int:
        return len(self.joint_names)

    def effort_limits(self, blend: Any) -> Any:
        """Per joint: blend 0 = the URDF's effort limit, 1 = the MJCF's (numpy or jax)."""
        return self.urdf_effort_limit + blend * (self.effort_limit - self.urdf_effort_limit)


CONTROL_PERIOD_S = 0.02  # 50 Hz, the policy rate


def sole_length(m: mujoco.MjModel) -> float:
    """Heel to toe of the feet's boxes (both the same)."""
    left, right = (2.0 * float(m.geom(n).size[0]) for n in ("left_foot", "right_foot"))
    assert abs(left - right) < 1e-9, (left, right)
    return left


def load_robot(path: Path | str = MODEL_PATH) -> Robot:
    """The robot of an MJCF: ours (`MODEL_PATH`, with leg collisions) unless another is named
    (`reemc_feet_only.xml`, the model v1 and v2 were trained on)."""
    m = load_model(path)
    names = leg_joint_names(m)
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY)
    qadr = np.array([m.jnt_qposadr[j] for j in jids])
    vadr = np.array([m.jnt_dofadr[j] for j in jids])
    sensors = {}
    for s in range(m.nsensor):
        n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, s)
        a = m.sensor_adr[s]
        sensors[n] = slice(int(a), int(a + m.sensor_dim[s]))
    substeps = int(round(CONTROL_PERIOD_S / m.opt.timestep))
    assert abs(substeps * m.opt.timestep - CONTROL_PERIOD_S) < 1e-9
    return Robot(
        model=m,
        joint_names=tuple(names),
        qpos_adr=qadr,
        qvel_adr=vadr,
        lower=m.jnt_range[jids, 0].copy(),
        upper=m.jnt_range[jids, 1].copy(),
        default_q=m.key_qpos[key][qadr].copy(),
        init_qpos=m.key_qpos[key].copy(),
        kp=m.actuator_gainprm[:, 0].copy(),
        kd=-m.actuator_biasprm[:, 2].copy(),
        effort_limit=m.actuator_forcerange[:, 1].copy(),
        urdf_effort_limit=np.array([urdf_effort_limit(n) for n in names]),
        mass=float(m.body_subtreemass[1]),
        sole_length=sole_length(m),
        sensor=sensors,
        mjcf_sha256=model_sha256(path),
        control_substeps=substeps,
        control_period_s=CONTROL_PERIOD_S,
    )
