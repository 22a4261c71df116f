"""The reference lockstep runner: the very agent and plant nodes of the emulator, one object per
process, on the in-memory bus, every message encoded, routed and decoded as on Zenoh.

``zenfdi simulate`` runs :func:`zenfdi.orchestrator.lockstep.runner.simulate`, which drives the same core,
reception rules, link models and plant batched over the team; this runner is what it is checked
against (``tests/unit/orchestrator/lockstep/test_lockstep_equivalence.py``).

Order within an agent period: every agent ticks, robot 1 first, on the poses stamped t_n and the Y_j
its neighbours published at t_(n-1) (synchronous update, one period of message age); then the plant
integrates the period in ``plant_steps_per_tick`` steps with the commands just sent.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from zenfdi.agents.core import AgentOutputs
from zenfdi.agents.node import AgentNode
from zenfdi.agents.thresholds.tables import thresholds_for
from zenfdi.bus.memory import MemoryBus
from zenfdi.orchestrator.lockstep.runner import POLL_EVERY, RunTime, write_results
from zenfdi.orchestrator.results.summary import Summary
from zenfdi.orchestrator.run.preflight import preflight, warn_at_start
from zenfdi.orchestrator.run.recorder import Recorder
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.scenario import Scenario
from zenfdi.wire.keys import Keys


def simulate_with_nodes(
    scenario: Scenario,
    out: Path,
    figures: bool = True,
    progress: Callable[[float], None] | None = None,
    on_tick: Callable[[int, list[AgentOutputs | None]], None] | None = None,
) -> Summary:
    """Run the scenario to its end and write the results layout in ``out``; returns the summary.

    ``progress`` gets the fraction done now and then; ``on_tick`` every agent's outputs (each a batch of
    one) at every tick.
    """
    now = RunTime()
    bus = MemoryBus(clock=now)
    keys = Keys("lockstep")
    count = scenario.robots.count
    age = preflight(scenario, "lockstep")
    warn_at_start(scenario, age)
    table = thresholds_for(scenario, range(count), age)
    recorder = Recorder(bus, scenario, keys, out)
    agents = [AgentNode(bus, scenario, i + 1, table.row(i), keys, age, runner="lockstep") for i in range(count)]
    plant = PlantNode(bus, scenario, keys, plant_rng(scenario))
    agent_dt, plant_dt, ratio = scenario.agent_dt, scenario.plant_dt, scenario.plant_steps_per_tick
    plant.publish_poses(0.0, 0.0)
    for agent in agents:  # Y_i(0) from the poses of t = 0, known to every neighbour at tick 0
        agent.initialize(0.0)
    for n in range(scenario.ticks):
        now.t = n * agent_dt
        outputs = [agent.tick(n, now.t) for agent in agents]
        if on_tick is not None:
            on_tick(n, outputs)
        for s in range(ratio):
            m = n * ratio + s
            now.t = m * plant_dt
            plant.step(m, now.t, publish=s == ratio - 1)
        if n % POLL_EVERY == 0:
            recorder.poll()
            if progress is not None:
                progress(n / scenario.ticks)
    end = scenario.ticks * agent_dt
    for agent in agents:
        agent.finish(end)
    plant.finish(end)
    return write_results(scenario, recorder, out, age, figures)
