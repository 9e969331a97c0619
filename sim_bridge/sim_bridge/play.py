"""How the bridge plays a scenario (`sim_bridge --scenario`): pure decisions per tick.

The lockstep loop asks, for the tick stamped t_k: publish its sensors? (not in a sensor
dropout), apply the node's answer? (not in a command drop), and which /cmd_vel to publish for
the next tick. The command for tick k is published after the answer to tick k-1 and before
tick k's sensors, so the node has exactly `command_at(t_k)` when it ticks k (it takes a Twist
when it arrives, and ticks when a tick's sensors are complete).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from sim_bridge.scenario import Command, CommandRanges, Scenario
from sim_bridge.sim import Push, SimConfig


def scenario_pushes(s: Scenario) -> tuple[Push, ...]:
    """The scenario's pushes as Sim pushes on base_link, heading frame at onset."""
    return tuple(
        Push(p.start_s, p.duration_s, (p.force_xy[0], p.force_xy[1], 0.0), frame="heading")
        for p in s.pushes
    )


def scenario_sim_config(s: Scenario, base: SimConfig) -> SimConfig:
    """`base` playing the scenario: its variant, and its pushes after any of `base`'s."""
    return dataclasses.replace(base, variant=s.variant, pushes=(*base.pushes, *scenario_pushes(s)))


@dataclass(frozen=True)
class ScenarioPlay:
    scenario: Scenario
    ranges: CommandRanges

    def sensors_on(self, t_s: float) -> bool:
        return not self.scenario.fault_active("sensor_dropout", t_s)

    def commands_on(self, t_s: float) -> bool:
        return not self.scenario.fault_active("command_drop", t_s)

    def command(self, t_s: float) -> Command:
        return self.scenario.commands.command_at(t_s, self.ranges)
