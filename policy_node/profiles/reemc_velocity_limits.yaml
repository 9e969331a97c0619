# REEM-C leg joint velocity limits (rad/s): the node's default limit on how fast position
# targets may move (parameter target_max_rate: [] takes them from here). The MJCF has no
# velocity limits, so this file is the one source of them; the node embeds it at build time.
#
# Source: PAL's URDF, pal-robotics/reemc_robot @ 0169bb8 (kinetic-devel, 1.0.20),
# reemc_description/urdf/leg/leg.urdf.xacro, xacro argument leg_version = v1 (the newer legs,
# whose effort limits the robustness box uses: sim_bridge/sim_bridge/box.py); the same limit for
# both legs. Tabulated in shared/reference/reemc_facts.md §1 "Limits" (vel v0 / v1).
source: "pal-robotics/reemc_robot@0169bb8 reemc_description/urdf/leg/leg.urdf.xacro leg_version=v1"
velocity_limits:
  leg_left_1_joint: 2.74
  leg_left_2_joint: 3.94
  leg_left_3_joint: 6.0
  leg_left_4_joint: 4.25
  leg_left_5_joint: 4.0
  leg_left_6_joint: 3.94
  leg_right_1_joint: 2.74
  leg_right_2_joint: 3.94
  leg_right_3_joint: 6.0
  leg_right_4_joint: 4.25
  leg_right_5_joint: 4.0
  leg_right_6_joint: 3.94
