# The robot as PAL's URDF describes it rather than pal_mjlab: 68.6 kg in all (every body scaled
# by 68.6 / 81.17) and the URDF's leg effort limits (box.URDF_EFFORT_LIMITS, about half the MJCF's).
mass_scale: 0.8451
effort_limits: urdf
