"""REEM-C walk user tools: sim-in-the-loop demo, teleop, rosbag2 MCAP record/play."""
