"""The environment's configuration: gait clock, reward weights, domain randomisation, commands.

Frozen dataclasses, saved whole in each run's config.json and policy's provenance. The paper's
values and the shipped ones side by side; the robustness box's ranges come from
`sim_bridge/box.py`.
"""

from __future__ import annotations

import dataclasses

from sim_bridge import box


@dataclasses.dataclass(frozen=True)
class GaitClock:
    """Singh et al. 2022 periodic clock: one cycle = two steps, each double + single support."""

    double_support_s: float = 0.35
    single_support_s: float = 0.75

    @property
    def cycle_s(self) -> float:
        return 2.0 * (self.double_support_s + self.single_support_s)


# The paper's timing makes 1.1 s steps: 1.0 m/s would need 1.1 m steps, beyond the ~0.63 m a
# 0.86 m leg at 0.80 m base height can reach (2 * sqrt(0.86^2 - 0.80^2)). The shipped
# configuration shortens the cycle so every commanded speed is kinematically reachable
# (0.5 s steps -> 0.5 m at 1.0 m/s); the paper's clock stays selectable as `PAPER_CLOCK`.
PAPER_CLOCK = GaitClock(0.35, 0.75)


WALK_CLOCK = GaitClock(0.10, 0.40)


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """The paper's 17 terms (shared/reference/paper_*.tex §2.2), weights as published, and four
    of ours (`feet_separation`, `feet_slip`, `stand_drift`, `stand_feet_down`: 0 in the paper's
    configuration)."""

    lin_vel_tracking: float = 3.0
    yaw_rate_tracking: float = 3.0
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.1
    orientation: float = -10.0
    torque: float = -0.0002
    action_rate: float = -0.01
    stand_still: float = -0.5
    termination: float = -1.0
    stance_contact: float = 0.02
    swing_velocity: float = 0.2
    contact_force: float = -0.01
    gait_phase: float = 1.0
    joint_vel_rate: float = -0.001
    pose: float = -0.4
    head_over_base: float = -2.0
    base_height: float = -100.0
    # not in the paper: a hinge on feet closer than about the standing width
    # (`EnvConfig.feet_separation_min`)
    feet_separation: float = 0.0
    # not in the paper: squared horizontal speed of a sole in contact (legged_gym's feet slip)
    feet_slip: float = 0.0
    # not in the paper: base speed over the ground (m/s, plus the yaw rate in rad/s) at a
    # standing command. `stand_still` charges the joints' deviation, not the base's motion, and
    # the tracking term at sigma 0.05 charges a 0.04 m/s creep 3 %: v2 at 462M crept 0.78 m in
    # 20 s at a zero command (limit 0.2 m). Linear, so a slow creep costs in proportion.
    stand_drift: float = 0.0
    # not in the paper: feet out of contact at a standing command. `stance_contact` pays the
    # soles' normalised force, which sums to the same 1 whether both feet carry half the weight
    # or one carries it all, so a foot that keeps stepping at a zero command costs nothing
    # there: v2 at 486M lifted its right foot once per clock cycle, 65 % of the time, and
    # walked 0.83 m in 20 s.
    stand_feet_down: float = 0.0
    # not in the paper: left-right leg pairs touching (the MJCF's self_* contact sensors, 0-6
    # per period). With leg collisions in the model a touch already trips the robot; this
    # charges it before it falls (issue 33's A/B)
    self_contact: float = 0.0


# The paper's weights on the two clock-indicator terms (0.02, 0.2) are too small to shape a gait
# against 3 + 3 of tracking: at 17M steps of the first run the feet chattered in and out of
# contact ~15 times a second and skated 0.3-0.4 m/s in stance (training/runs/reemc_walk_v1/
# changes.json). The shipped configuration raises them; `PAPER_REWARDS` stays selectable.
PAPER_REWARDS = RewardWeights()


# It also charges feet closer than about the standing width: at 140M steps every fall of
# reemc_walk_v1's grid was the feet-crossed termination, sidestepping while turning
# (changes.json).
# And it charges a sole that moves while in contact: at 278M steps three quarters of the stance
# slip at 1.0 m/s was the touchdown tick, the swing foot landing at 1-2.5 m/s (the swing term
# pays foot speed until the clock says stance).
WALK_REWARDS = dataclasses.replace(
    PAPER_REWARDS, stance_contact=0.5, swing_velocity=0.5, feet_separation=-10.0, feet_slip=-0.5
)


# share of each command axis drawn at an end of its range in the shipped configuration
WALK_CMD_EXTREME_PROB = 0.5


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    enabled: bool = True
    friction: tuple[float, float] = (0.5, 1.25)
    mass_scale: tuple[float, float] = (0.9, 1.1)  # every link
    base_mass_add_kg: tuple[float, float] = (-3.0, 5.0)  # payload / lumping error
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.8, 1.2)
    latency_substeps: tuple[int, int] = (0, 1)  # 0-5 ms before a new target acts
    push_interval_s: tuple[float, float] = (4.0, 8.0)
    push_velocity: float = 0.4  # m/s kick of the base in xy
    noise_gyro: float = box.TRAINING_NOISE["gyro"]
    noise_gravity: float = box.TRAINING_NOISE["gravity"]
    noise_q: float = box.TRAINING_NOISE["joint_pos"]
    noise_qd: float = box.TRAINING_NOISE["joint_vel"]
    # --- the robustness box (sim_bridge/box.py); the defaults are reemc_walk_v1's training
    # whole-robot mass drawn uniformly (kg): below the model's, every link is scaled down; above,
    # the rest is a payload on the base. None: `base_mass_add_kg` alone, as v1 trained.
    whole_mass_kg: tuple[float, float] | None = None
    # per joint, effort limit = URDF + t * (MJCF - URDF) with t drawn here; None: the MJCF's
    effort_blend: tuple[float, float] | None = None
    # per episode: the IMU frame rotated by up to this (deg, roll and pitch each, uniform)
    imu_tilt_deg: float = 0.0
    # per episode: every noise standard deviation above times a factor drawn here
    noise_scale: tuple[float, float] = (1.0, 1.0)
    # How the box's axes (whole mass, kp, kd, effort, friction, latency, IMU mount, noise) are
    # drawn: from the whole range with this probability, independently per axis and draw, else
    # from its inner part, `box_inner` of the way from nominal to each end. The box asks for
    # every single axis at its extreme and the others near nominal, not for every axis at its
    # extreme at once; 1.0 draws the whole range always (as v1's ranges were drawn).
    box_full_prob: float = 1.0
    box_inner: float = 0.5
    # "independent": each axis drawn on its own as above; "mixture": the axes coupled in one
    # scenario per physics variant, shaped like what the box asks (`box_draw.py`), with these
    # weights of (nominal, one axis far, half corner, inner); "adr": the scenarios of an
    # automatic curriculum (`curriculum.py`, the native backend only)
    box_draw: str = "independent"
    box_mixture: tuple[float, float, float, float] = (0.2, 0.4, 0.3, 0.1)
    # Drive properties the box does not name and nobody identified on a real REEM-C (MuJoCo
    # Playground's G1 draws friction loss x0.5-2 and armature x1-1.05): per joint, joint damping
    # and rotor armature times a factor drawn here, and a friction loss (N m) drawn here (the
    # MJCF has none, so a factor would stay 0). None: the MJCF's, as v1 and v2 trained.
    joint_damping_scale: tuple[float, float] | None = None
    armature_scale: tuple[float, float] | None = None
    frictionloss_nm: tuple[float, float] | None = None
    # per episode and joint: the encoder reads its angle shifted by up to this (rad, uniform
    # within +-), as a calibrated robot's joint zero is off by a few mrad; 0: none (v1, v2)
    encoder_offset_rad: float = 0.0

    def follows_scenarios(self) -> bool:
        """The physics and per-episode axes follow one scenario per variant (`box_draw`): the
        mixture's, or the curriculum's."""
        return self.enabled and self.box_draw in ("mixture", "adr")

    def uniform_latency(self) -> bool:
        """v1's latency draw: uniform over `latency_substeps` from a numpy generator, not
        `mdp.latency_draw` (kept so v1's training and evaluation draw exactly as before)."""
        return self.box_full_prob >= 1.0 and self.box_draw == "independent"


# Domain randomisation over the whole robustness box (sim_bridge/box.py, DESIGN.md §9), each
# axis a little wider than the box so its edges are inside what training saw, not on the rim.
_MASS = box.AXIS["mass_kg"]


BOX_DR = DomainRandomization(
    friction=(box.AXIS["friction"].lo - 0.05, box.AXIS["friction"].hi + 0.05),
    mass_scale=(0.95, 1.05),  # every link on its own, on top of the whole-robot mass
    base_mass_add_kg=(0.0, 0.0),
    whole_mass_kg=(_MASS.lo - 1.5, _MASS.hi + 1.5),
    kp_scale=(box.AXIS["kp_scale"].lo - 0.05, box.AXIS["kp_scale"].hi + 0.1),
    kd_scale=(box.AXIS["kd_scale"].lo - 0.05, box.AXIS["kd_scale"].hi + 0.1),
    effort_blend=(box.AXIS["effort_blend"].lo - 0.05, box.AXIS["effort_blend"].hi),
    # 2 control periods are 8 substeps of the MJCF's 5 ms; one more for margin (a test checks
    # this against the MJCF)
    latency_substeps=(0, 9),
    imu_tilt_deg=box.AXIS["imu_roll_deg"].hi + 0.5,
    noise_scale=(0.0, box.AXIS["noise_scale"].hi + 0.2),
    # 200 N for 0.2 s is 0.42-0.58 m/s on 96-69 kg, spread over 0.2 s; a kick is harsher
    push_velocity=0.5,
    # every axis at once over its whole range: 97 % of episodes fell and stayed so for 14M steps
    # of reemc_walk_v2 (its changes.json); each axis whole a quarter of the time, else its inner
    # half, trains on what the box asks (one axis at an extreme, corners at half)
    box_full_prob=0.25,
)


# The box drawn as it is asked (`box_draw`: nominal, one axis far, half corners), with the drive
# properties nobody identified randomised too: joint damping x0.5-2 (the MJCF's 1 N m s/rad is a
# guess), rotor armature x0.8-1.25 (0.2 kg m^2 likewise), friction loss 0-0.6 N m per joint.
BOX_MIXTURE_DR = dataclasses.replace(
    BOX_DR,
    box_draw="mixture",
    joint_damping_scale=(0.5, 2.0),
    armature_scale=(0.8, 1.25),
    frictionloss_nm=(0.0, 0.6),
)


# The same, with the reaches of the box's axes set by an automatic curriculum (curriculum.py)
BOX_ADR_DR = dataclasses.replace(BOX_MIXTURE_DR, box_draw="adr")


# commands change every 1-3 s in the box's training, sometimes to zero (cmd_zero_prob), often
# across the range (cmd_extreme_prob draws the ends)
BOX_CMD_CHANGE_S = (1.0, 3.0)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    clock: GaitClock = WALK_CLOCK
    rewards: RewardWeights = WALK_REWARDS
    dr: DomainRandomization = DomainRandomization()
    # command ranges (paper): vx, vy, yaw rate; scaling in the observation
    cmd_lower: tuple[float, float, float] = (-0.3, -0.3, -0.5)
    cmd_upper: tuple[float, float, float] = (1.0, 0.3, 0.5)
    cmd_obs_scale: tuple[float, float, float] = (2.0, 2.0, 0.25)
    yaw_rate_obs_scale: float = 0.25
    cmd_zero_prob: float = 0.1  # share of episodes/segments with a zero command
    cmd_axis_zero_prob: float = 0.25  # each axis zeroed independently
    # Each axis is set to one end of its range with this probability, before the zeroing above.
    # Uniform draws rarely land near a corner of the range (sidestep + turn + full speed), where
    # reemc_walk_v1 at 140M steps fell and tracked worst (changes.json). The paper samples
    # uniformly: 0.
    cmd_extreme_prob: float = 0.0
    cmd_resample_s: float = 10.0
    # commands change after a random time drawn here (s), anywhere in the episode; None: every
    # `cmd_resample_s` on the dot (reemc_walk_v1)
    cmd_change_s: tuple[float, float] | None = None
    episode_s: float = 20.0
    tracking_sigma: float = 0.05  # docs/ARCHITECTURE.md 3b; legged_gym-style code uses 0.25
    base_height_target: float = 0.8
    min_base_height: float = 0.7
    max_tilt_rad: float = 0.8
    joint_limit_margin: float = 0.05
    min_feet_distance: float = 0.08  # lateral, heading frame: below, the feet would collide
    # Feet count as crossed (the termination, `feet_separation`) only while the soles overlap
    # fore-aft in the heading frame (closer than a sole's length). Off, the lateral distance
    # alone counts, and a diagonal walk's staggered feet (0.3-0.5 m apart fore-aft, their
    # sideways distance shrunk by vy x the step time: 0.15 m at vy 0.3) end the episode as
    # crossed, though they cannot touch. Off for runs configured before it existed.
    feet_cross_needs_overlap: bool = False
    # lateral distance of the sole sites below which `feet_separation` charges: 1 cm inside the
    # standing width (0.15 m), 2 cm before the soles' boxes touch (0.12 m; both from reemc.xml,
    # checked by a test)
    feet_separation_min: float = 0.14
    max_contact_force: float = 1500.0
    stand_still_threshold: float = 0.1
    # At a zero command (norm < stand_still_threshold) the clock's schedule asks for both feet in
    # stance and pays no gait-phase reward: otherwise the clock rewards stepping in place, and a
    # robot marching on the spot drifts (0.53 m in 20 s at 55M steps, reemc_walk_v1 changes.json;
    # shared/reference/peer_systems.md §3.9). The observation's clock keeps running either way,
    # so the node needs nothing new. The paper's configuration has no such gate.
    stand_at_zero_command: bool = True
    init_joint_noise: float = 0.05
    # action = default + scale * tanh(loc); per joint (hip yaw, roll, pitch, knee, ankle p, r)
    action_scale: tuple[float, ...] = (0.25, 0.25, 0.5, 0.6, 0.4, 0.25) * 2
