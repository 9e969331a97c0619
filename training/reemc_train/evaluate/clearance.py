"""How close the legs come to each other: the smallest distance between the left and the right
leg's collision primitives, and the soles' signed sideways separation, every control period.

Measured on the collision model (`sim_bridge.model.MODEL_PATH`, its `self_*` pairs) at the
physics' joint positions, whatever model the physics runs: on reemc_feet_only.xml (v1 and v2 as
trained), where legs pass through each other, a negative distance is how deep; on the collision
model it is a touch. Both files share every body and joint (a test), so one qpos means the same
posture in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from sim_bridge.model import MODEL_PATH, self_pairs

#: mj_geomDistance looks no further (m): a larger distance reads as this
CUTOFF_M = 0.5


@dataclass(frozen=True)
class Clearance:
    """One control period: the smallest left-right distance (m, < 0 overlapping), the pairs in
    contact, and the soles' sideways separation in the heading frame (left minus right, m;
    negative: the feet have crossed, whatever their fore-aft offset)."""

    min_distance_m: float
    pairs_touching: int
    sole_lateral_m: float


class LegClearance:
    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
        self.data = mujoco.MjData(self.model)
        self.pairs = self_pairs(self.model)
        if not self.pairs:
            raise ValueError(f"{MODEL_PATH} has no self_* pairs")
        self.soles = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_sole")
            for s in ("left", "right")
        ]

    def measure(self, qpos: np.ndarray) -> Clearance:
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        dist = [mujoco.mj_geomDistance(m, d, g1, g2, CUTOFF_M, None) for _, g1, g2 in self.pairs]
        return Clearance(
            min_distance_m=float(min(dist)),
            pairs_touching=int(sum(x < 0.0 for x in dist)),
            sole_lateral_m=self.sole_lateral(qpos[3:7]),
        )

    def sole_lateral(self, base_quat: np.ndarray) -> float:
        """Left sole minus right sole, sideways in the base's heading frame (after `measure`'s
        kinematics)."""
        w, x, y, z = base_quat
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        delta = self.data.site_xpos[self.soles[0]] - self.data.site_xpos[self.soles[1]]
        return float(-np.sin(yaw) * delta[0] + np.cos(yaw) * delta[1])
