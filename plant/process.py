"""The plant process: every robot's dynamics on a Zenoh session at the plant rate (``zenfdi plant``)."""

from __future__ import annotations

import time

from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.keys import Keys, check_run_id
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.process import Controls, FixedRate, OrchestratorWatch, StopFlag, fetch_scenario, fixed_rate_loop, install_stop_signals
from zenfdi.stats import percentiles


def run_plant(run: str, connect: list[str], listen: list[str], mode: str = "client", wait: float = 30.0) -> dict:
    stop = StopFlag()
    install_stop_signals(stop)
    keys = Keys(check_run_id(run))
    with ZenohBus.open(zenoh_config(mode, listen, connect), wait, describe="for the plant ") as bus:
        watch = OrchestratorWatch(bus, keys, stop)
        scenario = fetch_scenario(bus, keys, wait, stop)
        node = PlantNode(bus, scenario, keys, plant_rng(scenario))
        controls = Controls(bus, keys, watch, stop, node)
        token = bus.declare_alive(keys.alive_plant)
        start = controls.wait_for_start(wait)
        node.publish_poses(0.0, time.time())  # the initial poses, before t = 0, for the agents' first tick
        # step m integrates [t_m, t_m+1]; it runs at the deadline t_m+1, so its pose is current when sent
        rate = FixedRate(start=start + scenario.plant_dt, period=scenario.plant_dt, stop=stop)
        done = [-1]  # last step integrated: a late step integrates the whole gap

        def step(m: int) -> None:
            node.step(done[0] + 1, time.time(), dt=(m - done[0]) * scenario.plant_dt)
            done[0] = m

        cpu = fixed_rate_loop(rate, int(round(scenario.duration / scenario.plant_dt)), step, controls.drain)
        stats = node.finish(
            time.time(),
            extra={
                "missed_steps": rate.missed,
                "lateness_s": percentiles(rate.lateness),
                "cpu_per_step_s": percentiles(cpu),
                "cpu_process_s": time.process_time(),
                "stopped_by": stop.reason or "end of run",
            },
        )
        token.undeclare()
    return stats
