"""Will the run fit? The memory and the disk a run needs, estimated before anything starts.

Memory is dominated by the threshold tables: an observer's row is a (T, N) table of float64 for the
T agent ticks of the run, and building it takes up to :data:`TABLE_PEAK` tables' worth at once
(measured: a lockstep run of N = 100 at 10 Hz for 300 s peaks at 0.56 GB in ``paper`` mode and
1.2 GB in ``exact`` mode, a 240 MB table set). The lockstep runner builds every row in one process;
the emulator builds one row per agent process (all rows in each, for the bootstrapped age-aware
bound), and the agents run on this host unless they are launched elsewhere. Traces held in memory
are bounded (:data:`zenfdi.orchestrator.run.recorder.TRACE_MEMORY_BYTES`). Disk is the traces: per
observer T × (1 + 4N) floats, for the plant (plant steps) × (1 + 6N).

A run whose estimate exceeds what this host has is refused with one line, the same at ``--check`` as
at a real start. Both figures are estimates that err on the high side; hosts that do not report
their available memory are not checked.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.agents.thresholds.tables import route
from zenfdi.errors import RunError
from zenfdi.orchestrator.run.recorder import TRACE_MEMORY_BYTES
from zenfdi.scenario import Scenario

FLOAT_BYTES = 8
TABLE_PEAK = 5  # tables' worth held at once while a table is built (measured, rounded up)
PROCESS_BYTES = 40 * 2**20  # B private to each process (measured: 35 MB of an agent's 70 MB resident)
SHARED_BYTES = 40 * 2**20  # B of libraries every process maps from the same files (counted once)
USABLE_FRACTION = 0.9  # of the available memory or free disk a run may take
GIB = 2**30


@dataclass(frozen=True)
class Footprint:
    """The memory and disk a run needs, estimated before it starts (B)."""

    memory: int  # B this host needs at the peak
    disk: int  # B of results (traces) under --out
    tables: int  # B of threshold tables in memory at their peak (part of memory)


def estimate(scenario: Scenario, runner: str, age: AgeBound, agents_here: bool = True) -> Footprint:
    count, ticks = scenario.robots.count, scenario.ticks + 1
    row = ticks * count * FLOAT_BYTES  # one observer's table
    rows_per_agent = count if route(scenario, age) in ("bootstrapped", "window") else 1  # a bootstrap needs every row
    if runner == "lockstep":
        tables = TABLE_PEAK * count * row
        memory = SHARED_BYTES + PROCESS_BYTES + tables + TRACE_MEMORY_BYTES
    else:
        tables = TABLE_PEAK * rows_per_agent * row * (count if agents_here else 0)
        processes = 2 + (count if agents_here else 0)  # orchestrator, plant, agents
        memory = SHARED_BYTES + processes * PROCESS_BYTES + tables + TRACE_MEMORY_BYTES
    plant_steps = scenario.ticks * scenario.plant_steps_per_tick + 1
    observer_trace = ticks * (1 + 4 * count) * FLOAT_BYTES
    plant_trace = plant_steps * (1 + 6 * count) * FLOAT_BYTES
    disk = count * observer_trace + plant_trace + max(observer_trace, plant_trace)  # + the chunks of the last one
    return Footprint(memory=memory, disk=disk, tables=tables)


def available_memory() -> int | None:
    """B of memory this host can give (``MemAvailable``), or None where it does not say."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def free_disk(out: Path) -> int:
    folder = Path(out).resolve()
    while not folder.exists():
        folder = folder.parent
    return shutil.disk_usage(folder).free


def check_footprint(
    scenario: Scenario,
    runner: str,
    age: AgeBound,
    out: Path | None = None,
    agents_here: bool = True,
    memory: int | None = None,
    disk: int | None = None,
) -> Footprint:
    """The run's footprint, or :class:`RunError` when this host cannot hold it (``memory`` and
    ``disk`` default to what the host has now)."""
    need = estimate(scenario, runner, age, agents_here)
    memory = available_memory() if memory is None else memory
    shape = f"{scenario.robots.count} robots, {scenario.ticks + 1} ticks"
    if memory is not None and need.memory > USABLE_FRACTION * memory:
        raise RunError(
            f"memory: expected a run this host can hold ({memory / GIB:.1f} GiB available) but this one needs "
            f"about {need.memory / GIB:.1f} GiB ({need.tables / GIB:.1f} GiB of threshold tables for {shape}); "
            "shorten duration, or lower agents.rate or robots.count"
        )
    if out is not None:
        disk = free_disk(out) if disk is None else disk
        if need.disk > USABLE_FRACTION * disk:
            raise RunError(
                f"--out: expected room for the traces ({disk / GIB:.1f} GiB free under {out}) but they need "
                f"about {need.disk / GIB:.1f} GiB for {shape}; choose another folder or shorten the run"
            )
    return need


def describe(need: Footprint) -> dict[str, float]:
    return {"memory_gib": round(need.memory / GIB, 3), "disk_gib": round(need.disk / GIB, 3)}
