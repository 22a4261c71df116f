"""The agent process shell: one robot's node on a bus, at a fixed rate (``zenfdi agent``).

It takes the bus it runs on (a Zenoh session in the agent process, the in-memory bus in tests).
Start-up: fetch the scenario, admit its age bound, precompute this observer's thresholds, take the
first pose and publish Y_i(0) until every in-neighbour's Y_j(0) has arrived, then declare readiness
(the liveliness token the orchestrator gates the start on) and wait for the start.
"""

from __future__ import annotations

import logging
import time

from zenfdi.agents.age import admit
from zenfdi.agents.node import AgentNode
from zenfdi.agents.tables import thresholds_for
from zenfdi.bus import Bus
from zenfdi.errors import RunError
from zenfdi.keys import Keys
from zenfdi.scenario import Scenario
from zenfdi.shell import (
    WAITING_POLL_S,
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

# with tick_phase staggered, robot i ticks (i - 1) steps after t = n dt, so that N processes on few
# cores do not all wake at once: a step of about what one agent tick costs (measured: 0.5 ms of CPU in
# the step, about as much again in Zenoh's threads; a 0.5 ms step gave a y latency p50 of 7 ms at
# N = 50 on 2 cores, 1 ms gave 0.8 ms), at most half a period over the whole team. A Y_j then has at
# least dt minus the spread (>= dt / 2) to reach any receiver before the tick that uses it, and almost
# dt in a small team.
STAGGER_STEP = 1e-3  # s between consecutive robots' ticks
STAGGER_SPREAD = 0.5  # of the agent period, the most the team's phases spread over


def tick_phase(scenario: Scenario, robot: int) -> float:
    """s after t = n dt at which robot ``robot`` (1-based) ticks."""
    if scenario.emulator.tick_phase == "aligned":
        return 0.0
    step = min(STAGGER_STEP, STAGGER_SPREAD * scenario.agent_dt / scenario.robots.count)
    return (robot - 1) * step


def run_agent(bus: Bus, robot: int, keys: Keys, stop: StopFlag, wait: float = 30.0) -> AgentStats:
    """Fetch the scenario, precompute this observer's thresholds, hand over the initial estimates,
    declare readiness, wait for the start, run the ticks, publish the final statistics."""
    watch = OrchestratorWatch(bus, keys, stop, grace=wait)
    scenario = fetch_scenario(bus, keys, wait, stop)
    if not 1 <= robot <= scenario.robots.count:
        raise RunError(f"--robot: expected a robot in 1..{scenario.robots.count} but found {robot}")
    age = admit(scenario, "emulator")
    table = thresholds_for(scenario, [robot - 1], age)
    node = AgentNode(bus, scenario, robot, table.row(robot - 1), keys, age)
    controls = Controls(bus, keys, scenario.robots.count, watch, stop, node, node.drops)
    handshake(node, watch, stop, wait)
    token = bus.declare_alive(keys.alive_agent(robot))  # ready: the orchestrator may start us now
    try:
        start = controls.wait_for_start(wait, between=lambda: node.initialize(time.time()))
        node.start_wall = start
        rate = FixedRate(start=start + tick_phase(scenario, robot), period=scenario.agent_dt, stop=stop)
        log.debug("agent %d starts at %.3f", robot, start)

        def step(tick: int) -> None:
            node.tick(tick, time.time())

        cpu = fixed_rate_loop(rate, scenario.ticks, step, controls.drain)
        return node.finish(time.time(), loop_timing(rate, cpu, stop))
    finally:
        token.undeclare()


def handshake(node: AgentNode, watch: OrchestratorWatch, stop: StopFlag, wait: float) -> None:
    """Until the first pose and every in-neighbour's initial estimate are here (or ``wait`` s)."""
    deadline = time.monotonic() + wait
    while not node.initialize(time.time()):
        watch.check()
        if stop:
            raise RunError(f"stopped ({stop.reason}) during the start-up handshake")
        if time.monotonic() > deadline:
            missing = [str(j) for j, link in node.links.items() if not (link.held or link.used)]
            what = (
                "no pose from the plant"
                if node.pose is None
                else f"no initial estimate from robots {', '.join(missing)}"
            )
            raise RunError(f"agent {node.robot}: expected the start-up handshake within {wait:.0f} s but had {what}")
        stop.wait(WAITING_POLL_S)
