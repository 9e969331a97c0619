"""The harness: base held where reset puts it, feet off the floor, any variant."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge import harness
from sim_bridge.model import MODEL_PATH
from sim_bridge.sim import ModelError, Sim, SimConfig
from sim_bridge.variant import Variant


def test_the_base_stays_put_while_the_legs_move() -> None:
    sim = Sim(SimConfig(harness_clearance_m=0.05, variant=Variant(kp_scale=0.7, payload_kg=10)))
    p0 = sim.reset(base_yaw=0.5).ground_truth.position.copy()
    for k in range(150):
        sim.set_targets_by_name(
            sim.joint_names, sim.default_pose + 0.03 * np.sin(2 * np.pi * 2.0 * k * 0.02)
        )
        sim.step_control_period()
    snap = sim.read_sensors()
    assert np.linalg.norm(snap.ground_truth.position - p0) < 1e-4
    assert abs(snap.left_foot.force[2]) < 1.0
    assert abs(snap.right_foot.force[2]) < 1.0
    # the legs did move
    assert np.ptp(snap.joints.position - sim.default_pose) > 1e-3


def test_free_robot_unchanged_and_bad_clearance_refused() -> None:
    assert Sim().model.neq == 0
    assert harness.harness_id(harness.harness_model(MODEL_PATH)) >= 0
    with pytest.raises(ValueError, match="clearance"):
        SimConfig(harness_clearance_m=-1.0)
    with pytest.raises(ModelError, match="harness"):
        Sim(SimConfig(harness_clearance_m=0.05), model=Sim().base_model)
