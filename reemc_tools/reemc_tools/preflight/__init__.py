"""The preflight: a GO / NO-GO report on whether a policy is ready for the robot (issue 16).

- `battery`: the default battery, generated from the robustness box (`sim_bridge.box`)
- `report`: the functional core (measurements, verdict, report.json / report.md; pure)
- `plots`: heatmaps, the worst run's tracking plot and filmstrip
- `runner`: the process shell (a namespace and a process group per scenario, two at a time)
- `run_one`: one scenario inside its namespace (sim_bridge + policy_node + a listener)
- `cli`: `launch_scripts/preflight`
"""
