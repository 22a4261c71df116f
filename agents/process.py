"""The agent process shell: one robot's node on a bus, at a fixed rate (``zenfdi agent``).

It takes the bus it runs on (a Zenoh session in the agent process, the in-memory bus in tests).
"""

from __future__ import annotations

import logging
import time

from zenfdi.agents.calibration import thresholds_for
from zenfdi.agents.node import AgentNode
from zenfdi.bus import Bus
from zenfdi.errors import RunError
from zenfdi.keys import Keys
from zenfdi.shell import (
    Controls,
    FixedRate,
    OrchestratorWatch,
    StopFlag,
    fetch_scenario,
    fixed_rate_loop,
    loop_timing,
)
from zenfdi.stats import AgentStats

log = logging.getLogger(__name__)


def run_agent(bus: Bus, robot: int, keys: Keys, stop: StopFlag, wait: float = 30.0) -> AgentStats:
    """Fetch the scenario, precompute this observer's thresholds, declare readiness, wait for the
    start, run the ticks, publish the final statistics."""
    watch = OrchestratorWatch(bus, keys, stop)
    scenario = fetch_scenario(bus, keys, wait, stop)
    if not 1 <= robot <= scenario.robots.count:
        raise RunError(f"--robot: expected a robot in 1..{scenario.robots.count} but found {robot}")
    table = thresholds_for(scenario, [robot - 1])
    node = AgentNode(bus, scenario, robot, table.row(robot - 1), keys)
    controls = Controls(bus, keys, scenario.robots.count, watch, stop, node, node.drops)
    token = bus.declare_alive(keys.alive_agent(robot))  # ready: the orchestrator may start us now
    try:
        start = controls.wait_for_start(wait)
        node.start_wall = start
        staggered = scenario.emulator.tick_phase == "staggered"
        phase = (robot - 1) / scenario.robots.count * scenario.agent_dt if staggered else 0.0
        rate = FixedRate(start=start + phase, period=scenario.agent_dt, stop=stop)
        log.debug("agent %d starts at %.3f", robot, start)

        def step(tick: int) -> None:
            node.tick(tick, time.time())

        cpu = fixed_rate_loop(rate, scenario.ticks, step, controls.drain)
        loop = loop_timing(rate, cpu, stop)
        return node.finish(time.time(), loop)
    finally:
        token.undeclare()
