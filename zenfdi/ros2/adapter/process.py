"""The adapter process shell (``zenfdi ros2``): one ROS 2 node for a run, on the run's bus and on the ROS
2 side (the same bus, or a second session to the robots' router).

It fetches the scenario, declares its node and endpoints to the ROS 2 graph, and, with a ``ros2``
plant, waits for every robot's first pose, then takes the plant's place (its liveliness token, the
handshake's poses, the plant's statistics at the end). From the start it runs at the command rate
(the agents' rate when it only publishes), until the end of the run, a stop message or the
orchestrator's end; the robots are told to stop (a zero Twist) whenever it ends.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable

from zenfdi.bus import AliveToken, Bus
from zenfdi.ros2.adapter.outlet import Outlet
from zenfdi.ros2.adapter.ros import RosNode
from zenfdi.ros2.adapter.team import TeamNode
from zenfdi.scenario import Fault, LinkSettings, Scenario
from zenfdi.shell import Controls, FixedRate, OrchestratorWatch, StopFlag, fetch_scenario, fixed_rate_loop, loop_timing
from zenfdi.stats import DropCounter
from zenfdi.wire.keys import Keys

log = logging.getLogger(__name__)


class Untouched:
    """What runtime changes do to an adapter without a team: nothing."""

    def add_fault(self, fault: Fault) -> None:
        """Faults act on the plant or the agents."""

    def end_fault(self, fault: Fault, end: float) -> None:
        """Faults act on the plant or the agents."""

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None:
        """Links are between agents."""


def run_adapter(
    bus: Bus,
    keys: Keys,
    stop: StopFlag,
    wait: float = 30.0,
    ros_bus: Bus | None = None,
    open_ros: Callable[[list[str]], contextlib.AbstractContextManager[Bus]] | None = None,
) -> DropCounter:
    """Run the adapter of run ``keys.run`` to its end. The ROS 2 side is ``ros_bus`` if given, else a
    session ``open_ros(endpoints)`` opens when the scenario's ``ros2.connect`` names a router, else
    ``bus``. Returns what it dropped."""
    watch = OrchestratorWatch(bus, keys, stop, grace=wait)
    scenario = fetch_scenario(bus, keys, wait, stop)
    with contextlib.ExitStack() as stack:
        if ros_bus is None and scenario.ros2.connect and open_ros is not None:
            ros_bus = stack.enter_context(open_ros(list(scenario.ros2.connect)))
        return _run(bus, ros_bus or bus, keys, stop, wait, scenario, watch)


def _run(
    bus: Bus, ros_bus: Bus, keys: Keys, stop: StopFlag, wait: float, scenario: Scenario, watch: OrchestratorWatch
) -> DropCounter:
    drops = DropCounter()
    ros = RosNode(ros_bus, scenario.ros2.domain, scenario.ros2.namespace, scenario.ros2.node)
    tokens: list[AliveToken] = []
    team: TeamNode | None = None
    try:
        team = TeamNode(bus, ros, scenario, keys, drops) if scenario.plant.kind == "ros2" else None
        outlet = Outlet(bus, ros, scenario, keys, drops) if scenario.ros2.publish else None
        controls = Controls(bus, keys, scenario.robots.count, watch, stop, team or Untouched(), drops)
        log.info("ROS 2 node %s in domain %d: %d endpoints", ros.entity.node, ros.domain, len(ros.publishers))
        if team is not None:
            team.wait_for_poses(wait, stop)
            tokens.append(bus.declare_alive(keys.alive_plant))
        tokens.append(bus.declare_alive(keys.alive_ros2))
        between = None if team is None else lambda: team.publish_initial_poses(time.time())
        start = controls.wait_for_start(wait, between=between)
        if outlet is not None:
            outlet.start_wall = start
        if team is not None:
            team.start(start)
        period = team.period if team is not None else scenario.agent_dt
        rate = FixedRate(start=start + period, period=period, stop=stop)
        # the outlet looks once per telemetry batch (agents send one every telemetry_every ticks)
        every = max(1, round(scenario.emulator.telemetry_every * scenario.agent_dt / period))

        def step(tick: int) -> None:
            if team is not None:
                team.step(time.time())
            if outlet is not None and tick % every == 0:
                outlet.drain()

        cpu = fixed_rate_loop(rate, round(scenario.duration / period), step, controls.drain)
        if outlet is not None:
            outlet.drain()
        if team is not None:
            team.halt()
            team.finish(time.time(), loop_timing(rate, cpu, stop))
            log.info(
                "forwarded %d poses, %.2f ms p99 from receipt to the agent",
                team.forwarded,
                1e3 * (team.forward_s.summary().p99 or 0.0),
            )
        return drops
    finally:
        if team is not None:
            team.halt()
        for token in tokens:
            token.undeclare()
        ros.close()
