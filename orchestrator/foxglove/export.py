"""``zenfdi export DIR``: the ``run.mcap`` of a results folder recorded without one (or again).

It reads what the folder holds (``scenario.yaml``, ``traces/*.npz`` in blocks, ``alarms.jsonl``,
``summary.json``) and feeds the same :class:`.view.RunView` the runners feed, so the channels are the
same as a recording's. The traces are read block by block and merged by time (memory: a block per
trace, whatever the length of the run). t = 0 is the folder's ``scenario.yaml`` modification time
(written at the start of the run) unless ``start_wall`` says otherwise. Faults and link changes
injected at run time are not in the folder's files the exporter reads: only the scenario's appear.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.foxglove.view import MCAP_NAME, RunView
from zenfdi.orchestrator.results.alarm_log import read_alarm_log
from zenfdi.orchestrator.results.summary import AlarmRecord, read_summary
from zenfdi.orchestrator.results.traces import BLOCK_BYTES, iter_trace
from zenfdi.scenario import scenario_from_yaml

OBSERVER_FIELDS = ["t", "residual", "threshold", "x_hat"]
LINK_FIELDS = ["link_age", "link_latency"]
PLANT_FIELDS = ["t", "points", "heading", "faulty"]


def _fields(path: Path) -> list[str]:
    with np.load(path) as arrays:
        return list(arrays.files)


def _blocks(path: Path, names: list[str], source: int, block_bytes: int) -> Iterator[tuple[float, int, dict]]:
    for block in iter_trace(path, names, block_bytes):
        if len(block["t"]):
            yield float(block["t"][0]), source, block


def export(
    folder: Path, out: Path | None = None, start_wall: float | None = None, block_bytes: int = BLOCK_BYTES
) -> Path:
    """Write ``out`` (default ``folder/run.mcap``) from the results in ``folder``; returns its path."""
    folder = Path(folder)
    scenario_file = folder / "scenario.yaml"
    if not scenario_file.is_file():
        raise ZenfdiError(f"{folder}: expected a results folder (with scenario.yaml) but found no scenario.yaml")
    scenario = scenario_from_yaml(scenario_file.read_text())
    summary = read_summary(folder / "summary.json") if (folder / "summary.json").is_file() else None
    traces = folder / "traces"
    count = scenario.robots.count
    sources: list[Iterator[tuple[float, int, dict]]] = []
    plant = traces / "plant.npz"
    if plant.is_file():
        sources.append(_blocks(plant, PLANT_FIELDS, 0, block_bytes))
    for i in range(1, count + 1):
        path = traces / f"observer-{i}.npz"
        if path.is_file():
            names = OBSERVER_FIELDS + (LINK_FIELDS if set(LINK_FIELDS) <= set(_fields(path)) else [])
            sources.append(_blocks(path, names, i, block_bytes))
    alarms = read_alarm_log(folder / "alarms.jsonl") if (folder / "alarms.jsonl").is_file() else []
    target = Path(out) if out is not None else folder / MCAP_NAME
    runner = summary.runner if summary is not None else "lockstep"
    view = RunView(scenario, runner, target, age=summary.age_bound if summary is not None else None)
    view.start(scenario_file.stat().st_mtime if start_wall is None else start_wall)
    pending = alarms[::-1]  # popped from the end: in the order written
    try:
        for _first, source, block in heapq.merge(*sources, key=lambda item: (item[0], item[1])):
            last = float(block["t"][-1])
            while pending and pending[-1].t <= last:
                _alarm(view, pending.pop())
            if source == 0:
                view.plant_telemetry(block["t"], block["points"], block["heading"], block["faulty"])
            else:
                view.agent_telemetry(
                    source,
                    block["t"],
                    block["residual"],
                    block["threshold"],
                    block["x_hat"],
                    block.get("link_age"),
                    block.get("link_latency"),
                )
        while pending:
            _alarm(view, pending.pop())
        for event in summary.plant_events if summary is not None else []:
            view.plant_event(event)
        end = summary.recorded_until if summary is not None and summary.recorded_until else None
        view.finish(summary, end=end)
    except BaseException:
        view.abandon()
        raise
    return target


def _alarm(view: RunView, record: object) -> None:
    if isinstance(record, AlarmRecord):
        view.alarm(record)
    else:
        view.link_alarm(record)  # type: ignore[arg-type]
