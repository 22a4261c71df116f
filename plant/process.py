"""The plant process: every robot's dynamics on a Zenoh session at the plant rate (``zenfdi plant``)."""

from __future__ import annotations

import time

from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.control import apply_controls
from zenfdi.keys import Keys, check_run_id
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.process import (
    FixedRate,
    OrchestratorWatch,
    StopFlag,
    fetch_scenario,
    install_stop_signals,
    drain_starts,
    stopped_by_orchestrator,
    wait_for_start,
)
from zenfdi.stats import percentiles


def run_plant(run: str, connect: list[str], listen: list[str], mode: str = "client", wait: float = 30.0) -> dict:
    stop = StopFlag()
    install_stop_signals(stop)
    keys = Keys(check_run_id(run))
    with ZenohBus.open(zenoh_config(mode, listen, connect), wait, describe="for the plant ") as bus:
        watch = OrchestratorWatch(bus, keys, stop)
        scenario = fetch_scenario(bus, keys, wait, stop)
        node = PlantNode(bus, scenario, keys, plant_rng(scenario))
        start_sub, stop_sub = bus.subscribe(keys.start, depth=8), bus.subscribe(keys.stop, depth=8)
        fault_sub = bus.subscribe(keys.fault_control, depth=64)
        link_sub = None
        token = bus.declare_alive(keys.alive_plant)
        start = wait_for_start(start_sub, watch, stop, wait)
        node.publish_poses(0.0, time.time())  # the initial poses, before t = 0, for the agents' first tick
        # step m integrates [t_m, t_m+1]; it runs at the deadline t_m+1, so its pose is current when sent
        rate = FixedRate(start=start + scenario.plant_dt, period=scenario.plant_dt, stop=stop)
        steps = int(round(scenario.duration / scenario.plant_dt))
        previous = -1
        cpu: list[float] = []
        while not stop:
            step = rate.next_tick()
            if step is None or step >= steps:
                break
            begin = time.thread_time()
            node.step(previous + 1, time.time(), dt=(step - previous) * scenario.plant_dt)
            cpu.append(time.thread_time() - begin)
            previous = step
            stopped_by_orchestrator(stop_sub, watch, stop, node.drops)
            drain_starts(start_sub, node.drops)
            apply_controls(fault_sub, link_sub, node, node.drops)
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
