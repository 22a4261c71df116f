"""The plant process shell: every robot's dynamics on a bus at the plant rate (``zenfdi plant``)."""

from __future__ import annotations

import time

from zenfdi.bus import Bus
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.shell import (
    Controls,
    FixedRate,
    OrchestratorWatch,
    StopFlag,
    fetch_scenario,
    fixed_rate_loop,
    loop_timing,
)
from zenfdi.stats import PlantStats
from zenfdi.wire.keys import Keys


def run_plant(bus: Bus, keys: Keys, stop: StopFlag, wait: float = 30.0) -> PlantStats:
    """Fetch the scenario, declare readiness, wait for the start, integrate to the end, report."""
    watch = OrchestratorWatch(bus, keys, stop, grace=wait)
    scenario = fetch_scenario(bus, keys, wait, stop)
    node = PlantNode(bus, scenario, keys, plant_rng(scenario))
    controls = Controls(bus, keys, scenario.robots.count, watch, stop, node, node.drops)
    token = bus.declare_alive(keys.alive_plant)
    try:
        # the poses of t = 0, repeated until the start: the agents take their initial estimate from them
        start = controls.wait_for_start(wait, between=lambda: node.publish_initial_poses(time.time()))
        node.start_wall = start
        # step m integrates [t_m, t_m+1]; it runs at the deadline t_m+1, so its pose is current when sent
        rate = FixedRate(start=start + scenario.plant_dt, period=scenario.plant_dt, stop=stop)
        done = -1  # last step integrated: a late step integrates the whole gap
        every = scenario.plant_steps_per_tick if scenario.plant.poses == "ticks" else 1
        sent = 0  # poses sent up to the one stamped sent * every plant periods (t = 0: the handshake's)

        def step(m: int) -> None:
            nonlocal done, sent
            reached = (m + 1) // every  # a late step may jump over a tick: its pose is sent all the same
            node.step(done + 1, time.time(), dt=(m - done) * scenario.plant_dt, publish=reached > sent)
            done, sent = m, max(sent, reached)

        cpu = fixed_rate_loop(rate, round(scenario.duration / scenario.plant_dt), step, controls.drain)
        loop = loop_timing(rate, cpu, stop)
        return node.finish(time.time(), loop)
    finally:
        token.undeclare()
