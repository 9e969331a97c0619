"""The REEM-C MJCF: the single source of truth for joints, limits, gains and the default pose."""

from __future__ import annotations

import hashlib
from pathlib import Path

import mujoco

MODEL_PATH = Path(__file__).with_name("reemc.xml")
STAND_KEY = "stand"


def load_model(path: Path | str = MODEL_PATH) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(path))


def model_sha256(path: Path | str = MODEL_PATH) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def leg_joint_names(model: mujoco.MjModel) -> list[str]:
    """Actuated joints in actuator order, which is the policy order."""
    names = []
    for a in range(model.nu):
        j = model.actuator_trnid[a, 0]
        names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j))
    return names
