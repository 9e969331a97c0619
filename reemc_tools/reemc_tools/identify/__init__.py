"""System identification by simulation: where in the robustness box is this robot?

`launch_scripts/identify BAG [BAG ...] --out DIR` replays a bag's commanded targets into the
MJCF in MuJoCo and fits the latency, the leg servos' kp/kd scales and the IMU's mount
(DESIGN.md §11). `--sim --variant FILE` is the self-test: the bridge plays a variant, the node
plays its excitation, and the identification must find the variant again.

Pure parts (recording, segments, replay, servo_fit, mount_fit, verdict) carry no I/O; `bagio`,
`report`, `selftest` and `cli` are the shell.
"""
