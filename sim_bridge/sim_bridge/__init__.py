"""sim_bridge: the MuJoCo REEM-C stand-in that speaks ROS 2 over DDS.

`sim_bridge.sim` is the pure physics (no DDS); `sim_bridge.bridge` is the DDS shell;
`sim_bridge.msgs` holds the Cyclone twins of the ROS 2 messages.
"""

__version__ = "0.1.0"
