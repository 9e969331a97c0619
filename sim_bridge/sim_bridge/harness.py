"""The robot hanging in a harness: its base held fixed in the world, the feet off the floor.

How an integrator first runs a real REEM-C (docs/DEPLOYING.md §4), and how the identification's
servo fit sees the legs alone (no contacts, no balance). The harness is a stiff weld of
`base_link` to the world, added to the MJCF as loaded (the file itself, and so every policy's
MJCF hash, is unchanged). The bridge plays it (`sim_bridge --harness CLEARANCE`) and the
identification replays into the very same model (`reemc_tools.identify.replay`), so both see
one harness.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

#: the weld's name in the model
HARNESS_EQ = "harness"
#: a weld as stiff as a 5 ms step allows (time constant 2 steps, critically damped) and nearly
#: hard (impedance 0.99-0.999): under the legs' excitation the base moves by ~2e-5 m
_SOLREF = (0.01, 1.0)
_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def harness_model(model_path: str | Path) -> mujoco.MjModel:
    """The MJCF at `model_path` with a weld `harness` from the world to `base_link`.

    The weld holds the base at the pose `hold` gives it (the reset pose)."""
    spec = mujoco.MjSpec.from_file(str(model_path))
    if spec.body("base_link") is None:
        raise ValueError(f"MJCF {model_path}: no body 'base_link' to hang in a harness")
    eq = spec.add_equality()
    eq.name = HARNESS_EQ
    eq.type = mujoco.mjtEq.mjEQ_WELD
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1 = "world"
    eq.name2 = "base_link"
    eq.solref = list(_SOLREF)
    eq.solimp = list(_SOLIMP)
    return spec.compile()


def harness_id(model: mujoco.MjModel) -> int:
    """The harness weld's index, or -1 when the model has none."""
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, HARNESS_EQ))


def hold(model: mujoco.MjModel, position: npt.ArrayLike, quat_wxyz: npt.ArrayLike) -> None:
    """Fix the base at `position` with orientation `quat_wxyz` (world frame)."""
    i = harness_id(model)
    if i < 0:
        raise ValueError("the model has no harness weld (harness_model builds one)")
    # weld data: anchor (3), body2's pose in body1's frame (pos 3, quat 4), torque scale
    model.eq_data[i, 0:3] = 0.0
    model.eq_data[i, 3:6] = np.asarray(position, dtype=np.float64)
    q = np.asarray(quat_wxyz, dtype=np.float64)
    model.eq_data[i, 6:10] = q / np.linalg.norm(q)
    model.eq_data[i, 10] = 1.0
