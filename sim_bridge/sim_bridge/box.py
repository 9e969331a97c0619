"""The robustness box: how far a real REEM-C may differ from our MJCF (DESIGN.md §9).

One definition, used three ways: training's domain randomisation draws from it (with a margin,
`reemc_train.env_config.BOX_DR`), the evaluator sweeps it in plain MuJoCo, and the preflight plays
it through the bridge over DDS. Plain data, no MuJoCo: every user derives what it needs.

Where a number is a fact about the robot rather than a choice, its source is
shared/reference/reemc_facts.md.
"""

from __future__ import annotations

from dataclasses import dataclass

#: whole-robot mass in PAL's URDF (reemc_full_ft_hey5); our MJCF follows pal_mjlab (81.17 kg)
URDF_TOTAL_MASS_KG = 68.6
#: largest payload the box asks for, on top of the model
MAX_PAYLOAD_KG = 15.0

#: The URDF's leg effort limits (leg_version v1, N·m) by joint number 1-6 (hip yaw, hip roll,
#: hip pitch, knee, ankle pitch, ankle roll), the same for both legs. Our MJCF's force ranges
#: come from pal_mjlab and are about twice these (reemc_facts.md §5).
URDF_EFFORT_LIMITS = (50.69, 71.4, 62.9, 140.4, 91.6, 71.48)


def urdf_effort_limit(joint_name: str) -> float:
    """`leg_left_4_joint` -> 140.4: the URDF's limit of a leg joint, by its number."""
    try:
        number = int(joint_name.split("_")[2])
        return URDF_EFFORT_LIMITS[number - 1]
    except (IndexError, ValueError):
        raise ValueError(f"no URDF effort limit for joint {joint_name!r}") from None


#: PAL's own position gains (pal_mjlab, REEM-C's Gazebo): reported, not required (§9)
PAL_KP, PAL_KD = 3000.0, 10.0


@dataclass(frozen=True)
class Axis:
    """One axis of the box. `nominal` is our model; `lo`..`hi` what a real robot may be."""

    name: str
    lo: float
    hi: float
    nominal: float
    unit: str
    why: str

    def points(self, n: int = 3) -> tuple[float, ...]:
        """`n` values from lo to hi, both ends included (the extremes come first and last)."""
        if n < 2:
            return (self.hi,)
        return tuple(self.lo + (self.hi - self.lo) * i / (n - 1) for i in range(n))

    def half(self) -> tuple[float, float]:
        """The two points halfway from nominal to each extreme."""
        return (
            self.nominal + 0.5 * (self.lo - self.nominal),
            self.nominal + 0.5 * (self.hi - self.nominal),
        )


# Every axis is a scalar a variant sets. Per-joint axes (kp, kd) apply one scale to all joints
# at a box point; training draws each joint separately inside the same range.
AXES: tuple[Axis, ...] = (
    Axis(
        "mass_kg",
        URDF_TOTAL_MASS_KG,
        81.17 + MAX_PAYLOAD_KG,
        81.17,
        "kg",
        "whole-robot mass: URDF 68.6 kg ... model + 15 kg payload",
    ),
    Axis("latency_periods", 0.0, 2.0, 0.0, "control periods", "sensor -> target latency"),
    Axis("kp_scale", 0.6, 1.5, 1.0, "x", "servo stiffness, every leg joint"),
    Axis("kd_scale", 0.6, 1.5, 1.0, "x", "servo damping, every leg joint"),
    Axis(
        "effort_blend",
        0.0,
        1.0,
        1.0,
        "URDF ... MJCF",
        "effort limits: 0 = URDF values, 1 = our MJCF's",
    ),
    Axis("friction", 0.3, 1.25, 1.0, "mu", "floor friction"),
    Axis("imu_roll_deg", -3.0, 3.0, 0.0, "deg", "IMU mounting error, roll"),
    Axis("imu_pitch_deg", -3.0, 3.0, 0.0, "deg", "IMU mounting error, pitch"),
    Axis("noise_scale", 0.0, 2.0, 1.0, "x training DR", "sensor noise"),
    Axis(
        "encoder_offset_rad",
        -0.02,
        0.02,
        0.0,
        "rad",
        "joint zero off after calibration: every leg joint reads its angle shifted by this",
    ),
)
AXIS: dict[str, Axis] = {a.name: a for a in AXES}

#: The sensor noise training randomises with (standard deviations): gyro rad/s, projected
#: gravity (unitless, ~ rad of tilt), joint position rad, joint velocity rad/s. The box's
#: `noise_scale` multiplies these.
TRAINING_NOISE = {"gyro": 0.05, "gravity": 0.02, "joint_pos": 0.01, "joint_vel": 0.3}

#: pushes the box asks to survive: 0.2 s, up to 200 N, any direction
PUSH_DURATION_S = 0.2
PUSH_MAX_N = 200.0
#: commands: any change at any time within the contract's ranges; the evaluator changes them
#: every 1-2 s (issue 13)
COMMAND_CHANGE_S = (1.0, 2.0)
