"""The recorder: drains alarms, telemetry, events and statistics from the bus and writes the results layout.

    <out>/scenario.yaml      resolved scenario, seed included
    <out>/alarms.jsonl       every raise/clear, appended and flushed as it arrives
    <out>/traces/observer-<i>.npz, traces/plant.npz   written as they come (:mod:`.traces`)
    <out>/summary.json       score + run figures (:func:`summarize`)

The same class serves the lockstep runner (memory bus) and the emulator (Zenoh bus), so the two
runners write the same files.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.orchestrator.analysis.guarantee import guarantee_record
from zenfdi.orchestrator.analysis.links import link_statistics
from zenfdi.orchestrator.analysis.scoring import LinkAlarmSpans, LinkChangeAt, impairment, score
from zenfdi.orchestrator.results.summary import (
    AgeBoundRecord,
    AlarmRecord,
    DropsByProcess,
    LinkAlarmRecord,
    Summary,
    summary_json,
)
from zenfdi.orchestrator.results.traces import TraceWriter
from zenfdi.plausibility import Plausibility, agent_stats_problem, drained, plant_stats_problem
from zenfdi.scenario import Fault, Scenario, scenario_to_yaml
from zenfdi.stats import AgentStats, DropCounter, PlantEventRecord, PlantStats, total_recovery
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys, robot_of
from zenfdi.wire.receive import decoded

if TYPE_CHECKING:
    from zenfdi.orchestrator.foxglove.view import RunView

LISTED_LINK_ALARMS = 1000  # communication alarm spans listed in summary.json (the first; all in alarms.jsonl)
TRACE_MEMORY_BYTES = 64 * 2**20  # B of telemetry the recorder holds in memory at most, all traces together


class Recorder:
    """Drains the run's alarms, telemetry, plant events and final statistics from the bus, writes
    alarms.jsonl and the traces as they come, and holds what the summary needs. ``clock``: the run
    time now (None before the start), for the plausibility checks of what arrives
    (:mod:`zenfdi.plausibility`); None in the lockstep runner, which hands over its own messages."""

    def __init__(
        self,
        bus: Bus,
        scenario: Scenario,
        keys: Keys,
        out: Path,
        clock: Callable[[], float | None] | None = None,
        view: RunView | None = None,
    ) -> None:
        """``clock``: the run time now (None before the start), which bounds what a sender can have sent;
        ``view``: where what is recorded also goes as Foxglove channels (``run.mcap``, live), if anywhere."""
        self.scenario, self.keys, self.out = scenario, keys, Path(out)
        self.view = view
        self.count = count = scenario.robots.count
        (self.out / "traces").mkdir(parents=True, exist_ok=True)
        (self.out / "scenario.yaml").write_text(scenario_to_yaml(scenario))
        self._alarm_file = (self.out / "alarms.jsonl").open("w")
        self._alarms = bus.subscribe(keys.alarms, depth=100_000, stamped=False)
        self._link_alarms = bus.subscribe(keys.link_alarms, depth=100_000, stamped=False)
        self._telemetry = bus.subscribe(keys.telemetries, depth=100_000, stamped=False)
        self._plant_telemetry = bus.subscribe(keys.plant_telemetry, depth=100_000, stamped=False)
        self._plant_events = bus.subscribe(keys.plant_events, depth=10_000, stamped=False)
        self._stats = bus.subscribe(keys.all_stats, depth=1_000, stamped=False)
        self._plant_stats = bus.subscribe(keys.plant_stats, depth=10, stamped=False)
        self._robots = msg.Expect.any_robot(count)
        self._process = msg.Expect.process(count)
        self._in_neighbours = {i: scenario.in_neighbours(i) for i in range(1, count + 1)}
        self.alarm_events: list[AlarmRecord] = []
        self.link_alarm_spans = LinkAlarmSpans()  # communication alarms, compact (events: alarms.jsonl)
        self.flagged: dict[tuple[int, int], bool] = {}  # (observer, target) -> alarm up now
        self.link_alarms_up: dict[tuple[int, int], bool] = {}  # (observer, source) -> communication alarm up
        self.late_ticks: dict[int, int] = {}  # agent -> ticks it stepped late so far (from its telemetry)
        self.plant_events: list[PlantEventRecord] = []
        self.agent_stats: dict[int, AgentStats] = {}
        self.plant_stats: PlantStats | None = None
        self.drops = DropCounter()
        self.plausible = Plausibility(scenario, clock)
        traces = self.out / "traces"
        budget = TRACE_MEMORY_BYTES // (count + 1)
        self._observer_traces = {i: TraceWriter(traces / f"observer-{i}.npz", budget) for i in range(1, count + 1)}
        self._plant_trace = TraceWriter(traces / "plant.npz", budget)

    # --- receive ---------------------------------------------------------------------------------

    def poll(self) -> None:
        self._receive_alarms()
        self._receive_link_alarms()
        self._receive_telemetry()
        self._receive_plant_telemetry()
        self._receive_plant_events()
        self._receive_statistics()

    def _receive_alarms(self) -> None:
        samples = drained(self._alarms, "alarm", self.drops)
        for _key, change, _ in decoded(msg.AlarmChange, samples, self._robots, self.drops, "alarm", self._on_grid):
            record = AlarmRecord(
                t=change.header.t,
                observer=change.header.sender,
                target=change.target,
                raised=change.raised,
                residual=change.residual,
                threshold=change.threshold,
            )
            self.alarm_events.append(record)
            if self.view is not None:
                self.view.alarm(record)
            self.flagged[(record.observer, record.target)] = record.raised
            self._alarm_file.write(record.model_dump_json() + "\n")
            self._alarm_file.flush()

    def _receive_link_alarms(self) -> None:
        samples, check = drained(self._link_alarms, "link_alarm", self.drops), self._on_grid
        for _key, change, _ in decoded(msg.LinkAlarmChange, samples, self._robots, self.drops, "link_alarm", check):
            record = LinkAlarmRecord(
                t=change.header.t,
                observer=change.header.sender,
                source=change.source,
                raised=change.raised,
                age=change.age,
            )
            self.link_alarm_spans.add(record)
            if self.view is not None:
                self.view.link_alarm(record)
            self.link_alarms_up[(record.observer, record.source)] = record.raised
            self._alarm_file.write(record.model_dump_json() + "\n")
            self._alarm_file.flush()

    def _receive_telemetry(self) -> None:
        samples = drained(self._telemetry, "telemetry", self.drops)
        for _key, batch, _ in decoded(
            msg.AgentTelemetry, samples, self._robots, self.drops, "telemetry", self._tick_rows
        ):
            self.record_agent_telemetry(batch)

    def _link_columns(self, batch: msg.AgentTelemetry) -> None:
        degree = len(self._in_neighbours[batch.header.sender])
        if batch.link_age is not None and batch.link_age.shape[1] != degree:
            raise WireError(f"expected link_age for {degree} in-neighbours but found {batch.link_age.shape[1]}")

    def _receive_plant_telemetry(self) -> None:
        samples = drained(self._plant_telemetry, "plant_telemetry", self.drops)
        check = self._plant_rows
        for _key, batch, _ in decoded(msg.PlantTelemetry, samples, self._process, self.drops, "plant_telemetry", check):
            self.record_plant_telemetry(batch)

    def _on_grid(self, key: str, change: msg.AlarmChange | msg.LinkAlarmChange) -> None:
        self.plausible.tick_message(change.KIND, key, change.header)

    def _in_order(self, _key: str, event: msg.PlantEvent) -> None:
        self.plausible.process_message("plant_event", event.header)

    def _tick_rows(self, key: str, batch: msg.AgentTelemetry) -> None:
        self.plausible.tick_message("telemetry", key, batch.header)
        self.plausible.telemetry_rows(batch.time, batch.header)
        self._link_columns(batch)

    def _plant_rows(self, _key: str, batch: msg.PlantTelemetry) -> None:
        self.plausible.process_message("plant_telemetry", batch.header)
        self.plausible.telemetry_rows(batch.time, batch.header, "plant_telemetry")

    def record_agent_telemetry(self, batch: msg.AgentTelemetry) -> None:
        """A valid telemetry batch of an observer (decoded here, or handed over by the lockstep runner)."""
        self.late_ticks[batch.header.sender] = batch.late_ticks
        rows = {"t": batch.time, "residual": batch.residual, "threshold": batch.threshold, "x_hat": batch.x_hat}
        if batch.link_age is not None and batch.link_latency is not None:
            rows.update(link_age=batch.link_age, link_latency=batch.link_latency)
        self._observer_traces[batch.header.sender].append(rows)
        if self.view is not None:
            self.view.agent_telemetry(
                batch.header.sender,
                batch.time,
                batch.residual,
                batch.threshold,
                batch.x_hat,
                batch.link_age,
                batch.link_latency,
            )

    def record_plant_telemetry(self, batch: msg.PlantTelemetry) -> None:
        self._plant_trace.append(
            {
                "t": batch.time,
                "points": batch.points,
                "heading": batch.heading,
                "command": batch.command,
                "faulty": batch.faulty,
            }
        )
        if self.view is not None:
            self.view.plant_telemetry(batch.time, batch.points, batch.heading, batch.faulty)

    def _receive_plant_events(self) -> None:
        samples, check = drained(self._plant_events, "plant_event", self.drops), self._in_order
        for _key, event, _ in decoded(msg.PlantEvent, samples, self._process, self.drops, "plant_event", check):
            self.plant_events.append(PlantEventRecord(t=event.header.t, what=event.what, robot=event.robot))
            if self.view is not None:
                self.view.plant_event(self.plant_events[-1])

    def _receive_statistics(self) -> None:
        def sender_of(key: str) -> msg.Expect:
            return msg.Expect.robot(self.count, robot_of(key) or 0)

        def one_possible(_key: str, final: msg.AgentFinal) -> None:
            self.plausible.final(final.header.sender, agent_stats_problem(self.scenario, final.stats))

        def plant_possible(_key: str, final: msg.PlantFinal) -> None:
            self.plausible.final(msg.PROCESS, plant_stats_problem(self.scenario, final.stats))

        samples = drained(self._stats, "stats", self.drops)
        for _key, final, _ in decoded(msg.AgentFinal, samples, sender_of, self.drops, "stats", one_possible):
            self.agent_stats[final.header.sender] = final.stats
        samples = drained(self._plant_stats, "plant_stats", self.drops)
        for _key, plant_final, _ in decoded(
            msg.PlantFinal, samples, self._process, self.drops, "stats", plant_possible
        ):
            self.plant_stats = plant_final.stats

    # --- write -----------------------------------------------------------------------------------

    def spool_traces(self) -> None:
        """Every trace's waiting batches onto disk (what a crash from now on would leave)."""
        for trace in [*self._observer_traces.values(), self._plant_trace]:
            trace.spool()

    def flagged_by_robot(self) -> dict[int, int]:
        """robot -> how many observers have their alarm on it up now."""
        counts: dict[int, int] = {}
        for (_observer, target), up in self.flagged.items():
            counts[target] = counts.get(target, 0) + up
        return counts

    def raised_count(self) -> int:
        """Robot alarms raised so far."""
        return sum(event.raised for event in self.alarm_events)

    def recorded_until(self) -> float:
        ends = [trace.last_t for trace in self._observer_traces.values() if trace.rows]
        return max(ends) if ends else 0.0

    def close(self) -> None:
        """Drain what is left, close the alarm log and write the final traces."""
        self.poll()
        self._alarm_file.close()
        for trace in [*self._observer_traces.values(), self._plant_trace]:
            trace.finish()


def summarize(
    scenario: Scenario,
    recorder: Recorder,
    runner: Literal["lockstep", "emulator"],
    age: AgeBound | None = None,
    faults: Sequence[Fault] | None = None,
    injected: frozenset[int] = frozenset(),
    link_changes: Sequence[LinkChangeAt] = (),
    **emulator: Any,
) -> Summary:
    """The run's summary. ``faults`` replaces the scenario's list when faults were injected or ended
    at run time; ``emulator`` holds the emulator-only fields of :class:`Summary`."""
    faults = list(scenario.faults if faults is None else faults)
    arcs = scenario.listened_arcs()
    impaired = impairment(scenario.network, arcs, link_changes)
    recorded_until = recorder.recorded_until()
    spans = recorder.link_alarm_spans
    proven = age is not None and age.proven
    agents = dict(sorted(recorder.agent_stats.items()))
    found = guarantee_record(scenario, age, agents, spans, scenario.ticks) if age is not None else None
    guarantee, outside = found if found is not None else (None, None)
    # the records are summed up in the guarantee (violation_runs): summary.json does not repeat them
    agents = {robot: stats.model_copy(update={"violations": []}) for robot, stats in agents.items()}
    scored = score(
        faults,
        recorder.alarm_events,
        recorder.count,
        scenario.duration,
        impaired,
        injected,
        recorded_until,
        spans,
        proven=proven,
        outside=outside,
    )
    return Summary(
        scenario=scenario.name,
        runner=runner,
        seed=scenario.seed,
        threshold=scenario.thresholds.mode,
        duration=scenario.duration,
        recorded_until=recorded_until,
        robots=recorder.count,
        age_bound=age_record(age) if age is not None else None,
        guarantee=guarantee,
        **dict(scored),
        link_alarms=spans.listed(LISTED_LINK_ALARMS),
        link_alarms_total=len(spans),
        plant_events=recorder.plant_events,
        dropped=DropsByProcess(
            recorder=recorder.drops.summary(),
            agents={str(r): s.dropped for r, s in agents.items()},
            plant=recorder.plant_stats.dropped if recorder.plant_stats else None,
        ),
        agents={str(r): s for r, s in agents.items()},
        network=link_statistics(scenario, agents),
        plant=recorder.plant_stats,
        recovery=total_recovery([s.recovery for s in agents.values() if s.recovery is not None]),
        **emulator,
    )


def age_record(age: AgeBound) -> AgeBoundRecord:
    return AgeBoundRecord(
        requested=age.requested,
        max_age=age.max_age,
        pose_age=age.pose_age,
        lags=age.lags,
        reason=age.reason,
        unbounded=list(age.unbounded),
        proven=age.proven,
        largest_admissible=age.largest_admissible,
        note=age.note,
        window=age.window,
    )


def write_summary(out: Path, summary: Summary) -> Summary:
    """Write ``out/summary.json`` and return the summary as written (floats rounded), which is what
    reading the file back gives."""
    text = summary_json(summary)
    temporary = out / "summary.json.tmp"
    temporary.write_text(text)
    temporary.replace(out / "summary.json")
    return Summary.model_validate_json(text)
