"""The REEM-C MJCF: the single source of truth for joints, limits, gains and the default pose."""

from __future__ import annotations

import hashlib
from pathlib import Path

import mujoco

#: the stand-in's model, with leg collisions (issue 33): the bridge, training and every
#: evaluation use it unless told otherwise
MODEL_PATH = Path(__file__).with_name("reemc.xml")
#: the model reemc_walk_v1 and v2 were trained on, byte for byte: only the feet collide, and
#: only with the floor. Its kinematics, inertias and actuators equal MODEL_PATH's (a test)
FEET_ONLY_PATH = Path(__file__).with_name("reemc_feet_only.xml")
STAND_KEY = "stand"
#: every contact pair between the left and the right leg is named with this prefix
SELF_PAIR_PREFIX = "self_"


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


def self_pairs(model: mujoco.MjModel) -> list[tuple[str, int, int]]:
    """The left-right leg pairs of a model: (name, geom1, geom2), in the compiled model's order."""
    out = []
    for p in range(model.npair):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_PAIR, p) or ""
        if name.startswith(SELF_PAIR_PREFIX):
            out.append((name, int(model.pair_geom1[p]), int(model.pair_geom2[p])))
    return out
