"""The run as Foxglove sees it: a sink the recorder (both runners) and :mod:`.export` feed with what
they already record, which turns it into the messages of :mod:`.channels` and logs them to the
outlets of the run (``run.mcap``, the live server, or both).

Times are absolute: the run's wall-clock start (:meth:`RunView.start`) plus run time, in ns. The
recording also holds the scenario as an attachment (``scenario.yaml``), metadata ``run`` (seed,
threshold mode, age bound, ...) at the start, and metadata ``summary`` (``summary.json`` and its main
figures) at the end.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.network import cut_windows
from zenfdi.orchestrator.foxglove import channels as ch
from zenfdi.orchestrator.foxglove import proto
from zenfdi.orchestrator.foxglove.outlets import LiveServer, McapOutlet, Outlet
from zenfdi.orchestrator.results.summary import AgeBoundRecord, AlarmRecord, LinkAlarmRecord, Summary
from zenfdi.scenario import Fault, Scenario, scenario_to_yaml
from zenfdi.stats import PlantEventRecord

if TYPE_CHECKING:
    from zenfdi.orchestrator.analysis.scoring import LinkChangeAt

MCAP_NAME = "run.mcap"
SECOND = 1_000_000_000


class RunView:
    """One run's channels, fed as the run goes (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        runner: str,
        mcap: Path | None,
        live: LiveServer | None = None,
        age: AgeBound | AgeBoundRecord | None = None,
    ) -> None:
        """``mcap``: the file to write (None: none); ``live``: the live server (None: none); ``age``:
        the run's age bound, for the metadata."""
        self.scenario, self.runner, self.age = scenario, runner, age
        self.count = scenario.robots.count
        specs = ch.channel_specs(self.count)
        self.mcap = McapOutlet(mcap, specs) if mcap is not None else None
        self.live = live
        self.outlets: list[Outlet] = [o for o in (self.mcap, live) if o is not None]
        self._loggers = {spec.topic: [o.logger(spec.topic) for o in self.outlets] for spec in specs}
        self.start_ns: int | None = None
        self._sources = {i: scenario.in_neighbours(i) for i in range(1, self.count + 1)}
        self._packed_sources = {i: proto.packed_sources(s) for i, s in self._sources.items()}
        self._robots_bin = -1
        self._labels_bin = -1
        self._path_bin = -1
        self._path: list[tuple[int, np.ndarray, np.ndarray]] = []  # (ns, points (N, 2), faulty (N,)) of the segment
        self._segment = 0
        self._open_alarms: dict[tuple[str, str], int] = {}  # (observer, target) -> start ns
        self._open_link_alarms: dict[tuple[str, str], int] = {}  # (observer, source) -> start ns
        self._logged_faults: list[Fault] = []
        self._scheduled: list[tuple[float, bytes, int]] = []  # (run time, span, ns) of the scenario's, latest first
        self.closed = False
        self.cpu_s = 0.0  # s of CPU this thread spent turning telemetry into messages and logging them

    @property
    def enabled(self) -> bool:
        return bool(self.outlets)

    # --- start -----------------------------------------------------------------------------------

    def start(self, start_wall: float | None = None) -> None:
        """Fix t = 0 at ``start_wall`` (epoch s; default now), then write the scenario, the run's
        metadata and the spans the scenario schedules (faults, link cuts). Idempotent."""
        if self.start_ns is not None:
            return
        self.start_ns = start = round((time.time() if start_wall is None else start_wall) * SECOND)
        scenario = self.scenario
        if self.mcap is not None:
            self.mcap.attach("scenario.yaml", "application/yaml", scenario_to_yaml(scenario).encode(), start)
            self.mcap.metadata("run", self._run_metadata(start))
        for fault in scenario.faults:
            self._fault_span(fault, injected=False)
        for j, i in scenario.listened_arcs():
            for begin, end in cut_windows(scenario.network, j, i):
                end_ns = None if end == float("inf") else self.ns(min(end, scenario.duration))
                meta = {"what": "link_cut", "source": str(j), "target": str(i)}
                self._scheduled.append((begin, ch.span(self.ns(begin), end_ns, meta), self.ns(begin)))
        self._scheduled.sort(key=lambda item: item[0])
        self._scheduled.reverse()  # popped from the end: earliest first, ties in the scenario's order

    def _release_scheduled(self, until: float) -> None:
        """The scheduled spans that start by run time ``until``: logged when the run gets there, so that
        a live viewer's clock never jumps ahead."""
        scheduled = self._scheduled
        while scheduled and scheduled[-1][0] <= until:
            _begin, data, ns = scheduled.pop()
            self._emit(ch.INJECTED, data, ns)

    def _run_metadata(self, start: int) -> dict[str, str]:
        scenario = self.scenario
        return {
            "scenario": scenario.name,
            "runner": self.runner,
            "seed": str(scenario.seed),
            "threshold_mode": scenario.thresholds.mode,
            "age_bound_requested": str(scenario.thresholds.max_age),
            "age_bound_max_age_s": _age_text(self.age),
            "age_bound_proven": "" if self.age is None else str(self.age.proven).lower(),
            "robots": str(self.count),
            "agent_rate_hz": f"{scenario.agents.rate:g}",
            "plant_rate_hz": f"{scenario.plant.rate:g}",
            "duration_s": f"{scenario.duration:g}",
            "start_wall_ns": str(start),
            "frame": ch.FRAME,
        }

    def _origin(self) -> int:
        if self.start_ns is None:
            self.start(None)
        return self.start_ns or 0

    def ns(self, t: float) -> int:
        """Absolute time (ns) of run time ``t`` (s)."""
        return self._origin() + round(t * SECOND)

    def _times(self, t: np.ndarray) -> list[int]:
        origin = self._origin()
        return (np.round(np.asarray(t, dtype=np.float64) * SECOND).astype(np.int64) + origin).tolist()

    def _emit(self, topic: str, data: bytes, ns: int) -> None:
        for log in self._loggers[topic]:
            log(data, ns)

    def _emit_all(self, topic: str, messages: list[bytes], times: list[int]) -> None:
        for log in self._loggers[topic]:
            for data, ns in zip(messages, times, strict=True):
                log(data, ns)

    # --- what the recorder records ---------------------------------------------------------------

    def agent_telemetry(
        self,
        observer: int,
        t: np.ndarray,
        residual: np.ndarray,
        threshold: np.ndarray,
        x_hat: np.ndarray,
        link_age: np.ndarray | None = None,
        link_latency: np.ndarray | None = None,
    ) -> None:
        """Observer ``observer``'s ticks: t (R,) s, residual and threshold (R, N) m, x_hat (R, N, 2) m,
        and when recorded the age and latency (R, D) s of the Y of each of its D in-neighbours."""
        if not self.outlets:
            return
        started = time.thread_time()
        times = self._times(t)
        run_times = np.asarray(t, dtype=np.float64).tolist()
        residual32 = np.ascontiguousarray(residual, dtype="<f4")
        threshold32 = np.ascontiguousarray(threshold, dtype="<f4")
        self._emit_all(ch.estimate_topic(observer), ch.estimates(times, np.asarray(x_hat)), times)
        rows = [proto.residuals(run_times[r], observer, residual32[r], threshold32[r]) for r in range(len(times))]
        self._emit_all(ch.residual_topic(observer), rows, times)
        if link_age is not None and link_latency is not None:
            unheard = np.asarray(link_age) < 0  # -1: no Y held from that in-neighbour yet
            age32 = np.where(unheard, np.nan, link_age).astype("<f4")
            latency32 = np.where(unheard, np.nan, link_latency).astype("<f4")
            sources = self._packed_sources[observer]
            rows = [
                proto.link_times(run_times[r], observer, sources, age32[r], latency32[r]) for r in range(len(times))
            ]
            self._emit_all(ch.links_topic(observer), rows, times)
        self.cpu_s += time.thread_time() - started

    def plant_telemetry(self, t: np.ndarray, points: np.ndarray, heading: np.ndarray, faulty: np.ndarray) -> None:
        """Plant steps: t (R,) s, points (R, N, 2) m, heading (R, N) rad, faulty (R, N)."""
        if not self.outlets:
            return
        started = time.thread_time()
        times = self._times(t)
        if len(times):
            self._release_scheduled(float(t[-1]))
        self._emit_all(ch.POSES, ch.poses(times, np.asarray(points), np.asarray(heading)), times)
        rows, self._robots_bin = ch.sample_rows(t, ch.ROBOTS_RATE, self._robots_bin)
        if len(rows):
            sampled = [times[row] for row in rows.tolist()]
            self._emit_all(ch.ROBOTS, ch.robots(sampled, np.asarray(points)[rows], np.asarray(faulty)[rows]), sampled)
        rows, self._labels_bin = ch.sample_rows(t, ch.LABELS_RATE, self._labels_bin)
        for row in rows.tolist():
            self._emit(ch.LABELS, ch.labels(times[row], np.asarray(points[row])), times[row])
        rows, self._path_bin = ch.sample_rows(t, ch.PATH_RATE, self._path_bin)
        run_times = np.asarray(t)
        for row in rows.tolist():
            segment = int(np.floor(run_times[row] / ch.PATH_SEGMENT + 1e-9))
            if segment > self._segment and len(self._path) > 1:
                self._flush_path()
            self._segment = max(self._segment, segment)
            self._path.append((times[row], np.array(points[row]), np.array(faulty[row])))
        self.cpu_s += time.thread_time() - started

    def _flush_path(self) -> None:
        if len(self._path) < 2:
            return
        ns = self._path[-1][0]
        points = np.stack([p for _, p, _ in self._path])
        faulty = np.stack([f for _, _, f in self._path])
        self._emit(ch.PATHS, ch.path_segment(ns, self._segment, points, faulty), ns)
        self._path = self._path[-1:]  # the next segment starts where this one ends

    def alarm(self, record: AlarmRecord) -> None:
        if not self.outlets:
            return
        ns = self.ns(record.t)
        state = "raised" if record.raised else "cleared"
        text = (
            f"observer {record.observer}: alarm on robot {record.target} {state} at t = {record.t:.3f} s "
            f"(residual {record.residual:.4g} m, threshold {record.threshold:.4g} m)"
        )
        meta = {"what": "alarm", "observer": str(record.observer), "target": str(record.target)}
        self._change(ch.ALARMS, ch.ALARM_SPANS, self._open_alarms, record.raised, ns, text, meta)

    def link_alarm(self, record: LinkAlarmRecord) -> None:
        if not self.outlets:
            return
        ns = self.ns(record.t)
        source = "its own pose" if record.source == 0 else f"the Y of robot {record.source}"
        state = "raised" if record.raised else "cleared"
        age = "never heard" if record.age is None else f"age {record.age:.3f} s"
        text = f"observer {record.observer}: communication alarm on {source} {state} at t = {record.t:.3f} s ({age})"
        meta = {"what": "communication_alarm", "observer": str(record.observer), "source": str(record.source)}
        self._change(ch.LINK_ALARMS, ch.LINK_ALARM_SPANS, self._open_link_alarms, record.raised, ns, text, meta)

    def _change(
        self, log: str, spans: str, open_: dict[tuple[str, str], int], raised: bool, ns: int, text: str, meta: dict
    ) -> None:
        """An alarm raised or cleared: a log entry, and its span once it clears (``meta``: what and who)."""
        self._emit(log, ch.log(ns, ch.LEVEL[raised], f"observer/{meta['observer']}", text), ns)
        key = (meta["observer"], meta.get("target", meta.get("source", "")))
        if raised:
            open_.setdefault(key, ns)
        elif key in open_:
            self._emit(spans, ch.span(open_.pop(key), ns, meta), ns)

    def plant_event(self, record: PlantEventRecord) -> None:
        if not self.outlets:
            return
        ns = self.ns(record.t)
        text = f"plant: {record.what}" + (f" (robot {record.robot})" if record.robot is not None else "")
        self._emit(ch.PLANT_EVENTS, ch.log(ns, ch.LEVEL[True], "plant", text), ns)

    def _fault_span(self, fault: Fault, injected: bool) -> None:
        end = None if fault.end is None else self.ns(fault.end)
        meta = {"what": "fault", "kind": fault.kind, "robot": str(fault.robot), "at_run_time": str(int(injected))}
        span = ch.span(self.ns(fault.start), end, meta)
        if injected:
            self._emit(ch.INJECTED, span, self.ns(fault.start))
        else:
            self._scheduled.append((fault.start, span, self.ns(fault.start)))
        self._logged_faults.append(fault)

    # --- end -------------------------------------------------------------------------------------

    def finish(
        self,
        summary: Summary | None,
        faults: Sequence[Fault] = (),
        link_changes: Sequence[LinkChangeAt] = (),
        end: float | None = None,
    ) -> None:
        """The spans still open (alarms up at the end: no end time), faults injected or ended at run
        time, runtime link changes, the summary as metadata; then close the recording."""
        if self.closed:
            return
        self.closed = True
        if self.outlets:
            end_ns = self.ns(self.scenario.duration if end is None else end)
            self._release_scheduled(float("inf"))  # and those starting after the run's end
            self._flush_path()
            for (observer, target), start in sorted(self._open_alarms.items(), key=lambda item: item[1]):
                meta = {"what": "alarm", "observer": observer, "target": target, "open": "1"}
                self._emit(ch.ALARM_SPANS, ch.span(start, None, meta), end_ns)
            for (observer, source), start in sorted(self._open_link_alarms.items(), key=lambda item: item[1]):
                meta = {"what": "communication_alarm", "observer": observer, "source": source, "open": "1"}
                self._emit(ch.LINK_ALARM_SPANS, ch.span(start, None, meta), end_ns)
            for fault in faults:
                if fault not in self._logged_faults:
                    self._fault_span(fault, injected=True)
            changes = sorted(link_changes, key=lambda c: c.t)
            for n, change in enumerate(changes):
                later = [c.t for c in changes[n + 1 :] if (c.source, c.target) == (change.source, change.target)]
                meta = {
                    "what": "link_change",
                    "source": str(change.source),
                    "target": str(change.target),
                    "settings": json.dumps(change.settings.model_dump(mode="json", exclude_none=True)),
                }
                start = self.ns(change.t)
                self._emit(ch.INJECTED, ch.span(start, self.ns(later[0]) if later else None, meta), start)
        if self.mcap is not None:
            if summary is not None:
                self.mcap.metadata(
                    "summary", summary_metadata(summary, self.live) | {"view_cpu_s": f"{self.cpu_s:.3f}"}
                )
            self.mcap.close()

    def abandon(self) -> None:
        """Close the recording without a summary (a run that failed): what was written stays readable."""
        if not self.closed and self.mcap is not None:
            self.closed = True
            self.mcap.close()


def _age_text(age: AgeBound | AgeBoundRecord | None) -> str:
    if age is None:
        return ""
    return "off" if age.max_age is None else f"{age.max_age:g}"


def summary_metadata(summary: Summary, live: LiveServer | None) -> dict[str, str]:
    """The summary as MCAP metadata: its JSON whole, and its main figures one per key."""
    values = {
        "json": summary.model_dump_json(),
        "alarms_raised": str(summary.alarms_raised),
        "false_alarms": str(len(summary.false_alarms)),
        "communication_alarms": str(summary.link_alarm_count),
        "recorded_until_s": f"{summary.recorded_until:g}",
    }
    for fault in summary.faults:
        median = fault.delay.median
        values[f"fault_robot_{fault.robot}_{fault.kind}_median_delay_s"] = "" if median is None else f"{median:g}"
    if summary.age_bound is not None:
        bound = summary.age_bound
        values["age_bound_max_age_s"] = "off" if bound.max_age is None else f"{bound.max_age:g}"
        values["age_bound_proven"] = str(bound.proven).lower()
    if live is not None:
        values["live_dropped"] = str(live.dropped)
    return values
