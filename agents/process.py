"""The agent process shell: one robot's node on a bus, at a fixed rate (``zenfdi agent``).

It takes the bus it runs on (a Zenoh session in the agent process, the in-memory bus in tests).
Start-up: fetch the scenario, admit its age bound, precompute this observer's thresholds, take the
first pose and publish Y_i(0) until every in-neighbour's Y_j(0) has arrived, then declare readiness
(the liveliness token the orchestrator gates the start on) and wait for the start.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from zenfdi.agents.node import AgentNode
from zenfdi.agents.thresholds.age import admit
from zenfdi.agents.thresholds.tables import thresholds_for
from zenfdi.bus import Bus
from zenfdi.errors import RunError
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
from zenfdi.wire.keys import Keys

log = logging.getLogger(__name__)

# With tick_phase staggered, the robots tick one after the other through the period instead of all at
# t = n dt, so that N processes on few cores do not all wake at once: a step of about what one agent
# tick costs (0.5 ms of CPU in the step, about as much again in Zenoh's threads), over at most
# STAGGER_SPREAD of the period: a wider spread lowers the latency and costs CPU, since fewer messages
# wait together and so fewer are handled per wake-up (measured: docs/performance.md, "Constants
# measured"). The order is the
# graph's Cuthill-McKee order, which keeps every pair of neighbours close in it (a ring's neighbours
# are at most 2 apart, where numbering order puts robots N and 1 a whole spread apart): a Y_j then
# has dt minus the phase gap of its link (at least dt / 2, by the step's bound) to reach its
# receiver before the tick that uses it.
STAGGER_STEP = 1e-3  # s between consecutive robots' ticks, at most
STAGGER_SPREAD = 0.75  # of the period, the most the team's ticks spread over (wider: lower latency, more CPU)


def neighbour_order(arcs: list[tuple[int, int]], count: int) -> list[int]:
    """Robots (1-based) in Cuthill-McKee order: breadth first from a robot of least degree, each
    robot's unvisited neighbours by increasing degree, which keeps neighbours close in the order (a
    ring comes out as 1, 2, N, 3, N - 1, ...: neighbours at most 2 apart)."""
    neighbours: dict[int, set[int]] = {i: set() for i in range(1, count + 1)}
    for j, i in arcs:
        if i != j:
            neighbours[i].add(j)
            neighbours[j].add(i)
    order: list[int] = []
    seen: set[int] = set()
    for root in sorted(neighbours, key=lambda r: (len(neighbours[r]), r)):  # every component
        if root in seen:
            continue
        seen.add(root)
        queue = [root]
        for robot in queue:
            order.append(robot)
            for nearby in sorted(neighbours[robot] - seen, key=lambda r: (len(neighbours[r]), r)):
                seen.add(nearby)
                queue.append(nearby)
    return order


def tick_phases(scenario: Scenario) -> np.ndarray:
    """(N,) s after t = n dt at which each robot ticks (index robot - 1)."""
    count, dt = scenario.robots.count, scenario.agent_dt
    if scenario.emulator.tick_phase == "aligned":
        return np.zeros(count)
    arcs = scenario.listened_arcs()
    position = np.empty(count, int)
    position[np.array(neighbour_order(arcs, count)) - 1] = np.arange(count)
    widest = max((abs(int(position[j - 1] - position[i - 1])) for j, i in arcs), default=1)
    step = min(STAGGER_STEP, STAGGER_SPREAD * dt / count, dt / (2 * max(1, widest)))
    return position * step


def tick_phase(scenario: Scenario, robot: int) -> float:
    """s after t = n dt at which robot ``robot`` (1-based) ticks."""
    return float(tick_phases(scenario)[robot - 1])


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
