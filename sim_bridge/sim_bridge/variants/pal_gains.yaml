# PAL's own position gains on every leg joint (pal_mjlab, REEM-C's Gazebo; box.PAL_KP/PAL_KD).
# DESIGN.md §9: reported, not required.   sim_bridge --variant sim_bridge/sim_bridge/variants/pal_gains.yaml
gains: [3000.0, 10.0]
