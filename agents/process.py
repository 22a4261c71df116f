"""The agent process: one robot's node on a Zenoh session, at a fixed rate (``zenfdi agent``)."""

from __future__ import annotations

import time

from zenfdi.agents.calibration import thresholds_for
from zenfdi.agents.node import AgentNode
from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.errors import RunError
from zenfdi.keys import Keys, check_run_id
from zenfdi.process import Controls, FixedRate, OrchestratorWatch, StopFlag, fetch_scenario, fixed_rate_loop, install_stop_signals
from zenfdi.stats import percentiles


def run_agent(robot: int, run: str, connect: list[str], listen: list[str], mode: str = "client", wait: float = 30.0) -> dict:
    stop = StopFlag()
    install_stop_signals(stop)
    keys = Keys(check_run_id(run))
    with ZenohBus.open(zenoh_config(mode, listen, connect), wait, describe=f"for agent {robot} ") as bus:
        watch = OrchestratorWatch(bus, keys, stop)
        scenario = fetch_scenario(bus, keys, wait, stop)
        if not 1 <= robot <= scenario.robots.count:
            raise RunError(f"--robot: expected a robot in 1..{scenario.robots.count} but found {robot}")
        table = thresholds_for(scenario, [robot - 1])
        node = AgentNode(bus, scenario, robot, table.row(robot - 1), keys)
        controls = Controls(bus, keys, watch, stop, node)
        token = bus.declare_alive(keys.alive_agent(robot))  # ready: the orchestrator may start us now
        start = controls.wait_for_start(wait)
        node.start_wall = start
        phase = (robot - 1) / scenario.robots.count * scenario.agent_dt if scenario.emulator.tick_phase == "staggered" else 0.0
        rate = FixedRate(start=start + phase, period=scenario.agent_dt, stop=stop)
        cpu = fixed_rate_loop(rate, scenario.ticks, lambda tick: node.tick(tick, time.time()), controls.drain)
        stats = node.finish(
            time.time(),
            extra={
                "missed_ticks": rate.missed,
                "skips": rate.skips[:50],
                "scheduled_ticks": rate.tick + 1,
                "lateness_s": percentiles(rate.lateness),
                "cpu_per_tick_s": percentiles(cpu),
                "cpu_process_s": time.process_time(),
                "stopped_by": stop.reason or "end of run",
            },
        )
        token.undeclare()
    return stats
