"""The recorder: drains alarms, telemetry, events and statistics from the bus and writes the results layout.

    <out>/scenario.yaml      resolved scenario, seed included
    <out>/alarms.jsonl       every raise/clear, appended and flushed as it arrives
    <out>/traces/observer-<i>.npz, traces/plant.npz
    <out>/summary.json       score + run figures
    <out>/figures/*.png

The same class serves the lockstep runner (memory bus) and the emulator (Zenoh bus), so the two
runners write the same files.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.orchestrator.scoring import impairment, score
from zenfdi import wire
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys, robot_of
from zenfdi.network import cut_windows
from zenfdi.scenario import Scenario, scenario_to_yaml
from zenfdi.stats import DropCounter


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write atomically, so that a crash mid-write leaves the previous checkpoint readable."""
    temporary = path.with_suffix(".tmp.npz")
    np.savez(temporary, **arrays)
    os.replace(temporary, path)


def fault_records(scenario: Scenario) -> list[dict[str, Any]]:
    return [fault.model_dump(mode="json") for fault in scenario.faults]


class Recorder:
    def __init__(self, bus: Bus, scenario: Scenario, keys: Keys, out: Path) -> None:
        self.scenario, self.keys, self.out = scenario, keys, Path(out)
        self.count = scenario.robots.count
        (self.out / "traces").mkdir(parents=True, exist_ok=True)
        (self.out / "scenario.yaml").write_text(scenario_to_yaml(scenario))
        self._alarm_file = (self.out / "alarms.jsonl").open("w")
        self._alarms = bus.subscribe(keys.alarms, depth=100_000)
        self._telemetry = bus.subscribe(keys.telemetries, depth=100_000)
        self._plant_telemetry = bus.subscribe(keys.plant_telemetry, depth=100_000)
        self._plant_events = bus.subscribe(keys.plant_events, depth=10_000)
        self._stats = bus.subscribe(keys.all_stats, depth=1_000)
        self._plant_stats = bus.subscribe(keys.plant_stats, depth=10)
        self.alarm_events: list[dict[str, Any]] = []
        self.plant_events: list[dict[str, Any]] = []
        self.agent_stats: dict[int, dict[str, Any]] = {}
        self.plant_stats: dict[str, Any] | None = None
        self.drops = DropCounter()
        self._observer_rows: dict[int, list[dict[str, np.ndarray]]] = {i: [] for i in range(1, self.count + 1)}
        self._plant_rows: list[dict[str, np.ndarray]] = []
        self._senders = range(1, self.count + 1)

    # --- receive ---------------------------------------------------------------------------------

    def poll(self) -> None:
        for _key, payload, _ in self._alarms.drain():
            try:
                body = wire.unpack(payload, "alarm", senders=self._senders)
                event = {
                    "t": float(body["t"]),
                    "observer": body["s"],
                    "target": wire.plain_field(body, "target", int),
                    "raised": wire.plain_field(body, "raised", bool),
                    "residual": float(wire.plain_field(body, "residual", (int, float))),
                    "threshold": float(wire.plain_field(body, "threshold", (int, float))),
                }
                if event["target"] not in self._senders:
                    raise WireError(f"target: expected a robot in 1..{self.count} but found {event['target']}")
            except WireError as exc:
                self.drops.drop("alarm", str(exc))
                continue
            self.alarm_events.append(event)
            self._alarm_file.write(json.dumps(event) + "\n")
            self._alarm_file.flush()
        for key, payload, _ in self._telemetry.drain():
            try:
                body = wire.unpack(payload, "telemetry", senders=self._senders)
                if body["s"] != robot_of(key):
                    raise WireError(f"expected sender {robot_of(key)} on {key} but found {body['s']}")
                rows = wire.plain_field(body, "rows", int)
                if not 1 <= rows <= 100_000:
                    raise WireError(f"rows: expected 1..100000 but found {rows}")
                batch = {
                    "t": wire.array_field(body, "time", (rows,)),
                    "residual": wire.array_field(body, "residual", (rows, self.count)),
                    "threshold": wire.array_field(body, "threshold", (rows, self.count)),
                    "x_hat": wire.array_field(body, "x_hat", (rows, self.count, 2)),
                }
            except WireError as exc:
                self.drops.drop("telemetry", str(exc))
                continue
            self._observer_rows[body["s"]].append(batch)
        for _key, payload, _ in self._plant_telemetry.drain():
            try:
                body = wire.unpack(payload, "plant_telemetry", senders=range(0, 1))
                rows = wire.plain_field(body, "rows", int)
                if not 1 <= rows <= 100_000:
                    raise WireError(f"rows: expected 1..100000 but found {rows}")
                batch = {
                    "t": wire.array_field(body, "time", (rows,)),
                    "points": wire.array_field(body, "points", (rows, self.count, 2)),
                    "heading": wire.array_field(body, "heading", (rows, self.count)),
                    "command": wire.array_field(body, "command", (rows, self.count, 2)),
                    "faulty": wire.array_field(body, "faulty", (rows, self.count)),
                }
            except WireError as exc:
                self.drops.drop("plant_telemetry", str(exc))
                continue
            self._plant_rows.append(batch)
        for _key, payload, _ in self._plant_events.drain():
            try:
                body = wire.unpack(payload, "event", senders=range(0, 1))
                self.plant_events.append(
                    {"t": float(body["t"]), "what": wire.plain_field(body, "what", str), "robot": wire.plain_field(body, "robot", int)}
                )
            except WireError as exc:
                self.drops.drop("plant_event", str(exc))
        for key, payload, _ in self._stats.drain():
            try:
                body = wire.unpack(payload, "stats", senders=self._senders)
                self.agent_stats[body["s"]] = wire.plain_field(body, "stats", dict)
            except WireError as exc:
                self.drops.drop("stats", str(exc))
        for _key, payload, _ in self._plant_stats.drain():
            try:
                body = wire.unpack(payload, "stats", senders=range(0, 1))
                self.plant_stats = wire.plain_field(body, "stats", dict)
            except WireError as exc:
                self.drops.drop("stats", str(exc))

    # --- write -----------------------------------------------------------------------------------

    def write_traces(self) -> None:
        for robot, batches in self._observer_rows.items():
            if not batches:
                continue
            merged = {name: np.concatenate([b[name] for b in batches]) for name in batches[0]}
            order = np.argsort(merged["t"], kind="stable")
            _save_npz(self.out / "traces" / f"observer-{robot}.npz", **{n: a[order] for n, a in merged.items()})
        if self._plant_rows:
            merged = {name: np.concatenate([b[name] for b in self._plant_rows]) for name in self._plant_rows[0]}
            order = np.argsort(merged["t"], kind="stable")
            _save_npz(self.out / "traces" / "plant.npz", **{n: a[order] for n, a in merged.items()})

    def recorded_until(self) -> float:
        ends = [b[-1]["t"][-1] for b in self._observer_rows.values() if b]
        return float(max(ends)) if ends else 0.0

    def finish(
        self,
        runner: str,
        extra: dict[str, Any] | None = None,
        figures: bool = True,
        faults: list | None = None,
        injected: set[int] | None = None,
        link_changes: list[dict[str, Any]] | None = None,
    ) -> dict[str, Any]:
        """Write traces and summary.json (and figures); returns the summary.

        ``faults`` replaces the scenario's list when faults were injected or ended at run time.
        """
        self.poll()
        self._alarm_file.close()
        self.write_traces()
        records = [f.model_dump(mode="json") for f in faults] if faults is not None else fault_records(self.scenario)
        for index in injected or ():
            records[index]["injected"] = True
        impaired = impairment(self.scenario.network, self.scenario.listened_arcs(), link_changes or [])
        scored = score(records, self.alarm_events, self.count, self.scenario.duration, impaired)
        summary = {
            "scenario": self.scenario.name,
            "runner": runner,
            "seed": self.scenario.seed,
            "threshold": self.scenario.thresholds.mode,
            "duration": self.scenario.duration,
            "recorded_until": self.recorded_until(),
            "robots": self.count,
            **scored,
            "alarms": len(self.alarm_events),
            "plant_events": self.plant_events,
            "dropped": {
                "recorder": self.drops.as_dict(),
                "agents": {str(r): s.get("dropped") for r, s in sorted(self.agent_stats.items())},
                "plant": (self.plant_stats or {}).get("dropped"),
            },
            "agents": {str(r): s for r, s in sorted(self.agent_stats.items())},
            "network": network_figures(self.scenario, self.agent_stats),
            "plant": self.plant_stats,
            **(extra or {}),
        }
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
        if figures:
            from zenfdi.orchestrator.figures import render_figures

            render_figures(self.out)
        return summary


def network_figures(scenario: Scenario, agent_stats: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per directed link j -> i: what was configured and what was measured at the receiver i."""
    links: dict[str, Any] = {}
    for j, i in scenario.listened_arcs():
        receiver = agent_stats.get(i, {}).get("links", {}).get(str(j), {})
        offered = receiver.get("offered")
        dropped = (receiver.get("dropped_cut") or 0) + (receiver.get("dropped_loss") or 0)
        links[f"{j}->{i}"] = {
            "configured": {
                **scenario.network.settings(j, i).model_dump(mode="json"),
                "cut_windows": [[a, None if b == float("inf") else b] for a, b in cut_windows(scenario.network, j, i)],
            },
            "sent": agent_stats.get(j, {}).get("published"),
            "offered": offered,
            "dropped": dropped,
            "dropped_cut": receiver.get("dropped_cut"),
            "dropped_loss": receiver.get("dropped_loss"),
            "measured_loss": dropped / offered if offered else None,
            "duplicated": receiver.get("duplicated"),
            "delivered": receiver.get("received"),
            "stale": receiver.get("stale"),
            "latency_s": receiver.get("latency_s"),
            "delay_s": receiver.get("delay_s"),
            "age_s": receiver.get("age_s"),
        }
    return {"links": links}


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
