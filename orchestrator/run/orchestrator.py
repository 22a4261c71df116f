"""The emulator's orchestrator (``zenfdi run``): launch, gate on liveliness, start, record, stop, score.

It runs on the bus it is given (a Zenoh session, router or client, opened by the CLI; the in-memory
bus in tests) and starts the plant and the agents through a :class:`Launcher` (child processes, or
nothing when they are started elsewhere).
"""

from __future__ import annotations

import datetime as dt
import logging
import resource
import secrets
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.bus import AliveWatch, Bus
from zenfdi.errors import RunError
from zenfdi.orchestrator.foxglove.outlets import LiveServer
from zenfdi.orchestrator.foxglove.view import MCAP_NAME, RunView
from zenfdi.orchestrator.results.summary import CpuSeconds, LostAgent, Summary, Timing
from zenfdi.orchestrator.run.inject import InjectionDesk
from zenfdi.orchestrator.run.preflight import preflight, warn_at_start
from zenfdi.orchestrator.run.recorder import Recorder, summarize, write_summary
from zenfdi.orchestrator.run.status import StatusLine, clock, status_text
from zenfdi.processes.children import Launcher, NoLauncher
from zenfdi.scenario import Scenario, scenario_to_yaml
from zenfdi.shell import USER_STOPS, StopFlag
from zenfdi.stats import AgentStats
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys, check_run_id, robot_of, run_id_from

log = logging.getLogger(__name__)

CHECKPOINT_EVERY = 10.0  # s between trace checkpoints on disk
POLL_PERIOD = 0.02  # s
START_REPEATS = 3  # the start is published this many times, 50 ms apart: one lost start must not stall a run
# A user's stop (SIGINT, SIGTERM) is over within 1 s at N = 5 and 3 s at N = 100 (bench/stop.py): the final
# statistics are waited for this long at most, and children that have not ended by then are signalled
# STOP_STEP_S apart; the figures are left to `zenfdi plot`
STOP_WAIT_S = 0.3
STOP_WAIT_PER_ROBOT_S = 0.005
STOP_STEP_S = 0.3


def default_run_id(scenario: Scenario) -> str:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return check_run_id(f"{run_id_from(scenario.name)[:40]}-{stamp}-{secrets.token_hex(2)}")


class Orchestrator:
    """The emulator's orchestrator: serves the scenario, launches the plant and the agents, waits for
    the handshake, starts the run, records it, watches who is alive, stops it, writes the results."""

    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        bus: Bus,
        launcher: Launcher,
        run_id: str,
        stop: StopFlag,
        wait: float = 30.0,
        figures: bool = True,
        where: str = "",
        status_stream: TextIO | None = None,
        age: AgeBound | None = None,
        mcap: bool | None = None,
        live: LiveServer | None = None,
    ) -> None:
        """``mcap``: write ``run.mcap`` (default: the scenario's ``outputs.mcap``); ``live``: also show
        the run on this Foxglove server."""
        self.scenario, self.out, self.bus, self.launcher = scenario, Path(out), bus, launcher
        self.run_id, self.keys = check_run_id(run_id), Keys(run_id)
        self.stop, self.wait, self.figures, self.where = stop, wait, figures, where
        self.status_stream = status_stream  # the live status line's terminal (default stderr)
        self.mcap = scenario.outputs.mcap if mcap is None else mcap
        self.live = live
        self.view: RunView | None = None
        agents_here = not isinstance(launcher, NoLauncher)
        # what the agents would refuse at their start, unless the caller has checked already
        self.age = age if age is not None else preflight(scenario, "emulator", out, agents_here)
        self.lost: list[LostAgent] = []
        self.plant_lost = 0
        self.rejoined: list[LostAgent] = []
        self.start_wall: float | None = None
        self.desk = InjectionDesk(scenario, self.keys, self.run_time)

    def run_time(self) -> float | None:
        return None if self.start_wall is None else time.time() - self.start_wall

    def run(self) -> Summary:
        started = time.time()
        try:
            return self._run(started)
        finally:
            self.launcher.stop_all(grace=0.0, step=STOP_STEP_S if self.user_stopped else 1.2)
            if self.view is not None:
                self.view.abandon()  # a run that failed: what was recorded stays readable

    @property
    def user_stopped(self) -> bool:
        """Stopped by SIGINT or SIGTERM: the user wants out, now."""
        return self.stop.reason in USER_STOPS

    def _run(self, started: float) -> Summary:
        scenario, keys, bus = self.scenario, self.keys, self.bus
        warn_at_start(scenario, self.age)
        served = msg.encode(msg.ScenarioAnswer(yaml=scenario_to_yaml(scenario)))
        bus.answer(keys.scenario, lambda _request: served)
        bus.answer(keys.inject, self.desk.handle)
        token = bus.declare_alive(keys.alive_orchestrator)
        self.view = view = RunView(
            scenario, "emulator", self.out / MCAP_NAME if self.mcap else None, self.live, self.age
        )
        recorder = Recorder(bus, scenario, keys, self.out, clock=self.run_time, view=view if view.enabled else None)
        watch = bus.watch_alive(keys.alive_any)
        log.info(
            "run %s: %s, %d agents at %g Hz, plant at %g Hz",
            self.run_id,
            self.where,
            scenario.robots.count,
            scenario.agents.rate,
            scenario.plant.rate,
        )
        spawned = self.launcher.launch(self.run_id, scenario.robots.count)
        if spawned:
            log.info("spawned %s", " ".join(f"{name}={pid}" for name, pid in spawned.items()))
        self._await_processes(watch)
        log.info("every process declared its liveliness %.1f s after launch", time.time() - started)
        start_wall = self._release_start()
        view.start(start_wall)
        self._record(recorder, watch, start_wall)
        interrupted = self.stop.reason or None
        recorder.plausible.end()  # final statistics are due from now on, not before
        bus.publish(keys.stop, msg.encode(msg.Stop()))
        ending = time.monotonic()
        self._collect_statistics(recorder)
        log.debug("end: final statistics after %.3f s", time.monotonic() - ending)
        hurry = self.user_stopped
        how = self.launcher.stop_all(grace=STOP_STEP_S if hurry else 2.0, step=STOP_STEP_S if hurry else 1.2)
        log.debug("end: children gone after %.3f s", time.monotonic() - ending)
        token.undeclare()
        recorder.close()
        log.debug("end: traces written after %.3f s", time.monotonic() - ending)
        summary = summarize(
            scenario,
            recorder,
            "emulator",
            age=self.age,
            faults=self.desk.faults,
            injected=frozenset(self.desk.injected),
            link_changes=self.desk.link_changes,
            run_id=self.run_id,
            interrupted=interrupted,
            timeline=sorted(self.desk.timeline + self._loss_timeline(), key=lambda e: e["t"]),
            lost_agents=self.lost,
            rejoined_agents=self.rejoined,
            process_exit=how,
            timing=timing_statistics(recorder.agent_stats, time.time() - started),
        )
        summary = write_summary(self.out, summary)
        view.finish(summary, faults=self.desk.faults, link_changes=self.desk.link_changes)
        if "accommodation" in scenario.model_fields_set:
            self._score_accommodation(recorder)
        if self.figures and self.user_stopped:
            log.info(
                "figures skipped (stopped by %s): `zenfdi plot` on the results folder draws them", self.stop.reason
            )
        elif self.figures:
            self._render_figures()
        log.info("results recorded%s", f" (interrupted: {interrupted})" if interrupted else "")
        return summary

    def _score_accommodation(self, recorder: Recorder) -> None:
        """``accommodation.json`` and ``.npz`` from the exclusions and compensations the agents reported in
        their final statistics and the plant's trace: the lockstep runner's scorer, on what was recorded."""
        from zenfdi.orchestrator.analysis.accommodation import plant_points, score_run

        missing = sorted(set(range(1, self.scenario.robots.count + 1)) - set(recorder.agent_stats))
        if missing:
            log.warning("accommodation scored without the events of robot(s) %s: no final statistics", missing)
        try:
            t, points = plant_points(self.out, self.scenario)
        except FileNotFoundError:
            log.warning("accommodation not scored: the run left no plant trace")
            return
        agents = dict(sorted(recorder.agent_stats.items()))
        score = score_run(self.out, self.scenario, agents, recorder.alarm_events, t, points)
        log.info(
            "accommodation: excluded %s (wrongly %s), final formation error %s m",
            [(e["robot"], round(e["t"], 2)) for e in score["excluded"]],
            score["excluded_wrongly"],
            score["final_formation_error"],
        )

    def _render_figures(self) -> None:
        """The figures, drawn in a thread so that a user's stop meanwhile is felt at once (the results
        are complete by then; the figures left undrawn are `zenfdi plot`'s)."""
        from zenfdi.orchestrator.analysis.figures import render_figures

        done, failed = threading.Event(), []

        def draw() -> None:
            try:
                render_figures(self.out, workers=1)  # not forked: this process still runs a Zenoh session
            except Exception as exc:  # noqa: BLE001 - handed over to the main thread, raised there
                failed.append(exc)
            finally:
                done.set()

        threading.Thread(target=draw, name="figures", daemon=True).start()
        while not done.wait(POLL_PERIOD):
            if self.user_stopped:
                log.info("figures stopped (%s): `zenfdi plot` on the results folder draws them", self.stop.reason)
                return
        if failed:
            raise failed[0]

    def _await_processes(self, watch: AliveWatch) -> None:
        keys = self.keys
        expected = {keys.alive_plant} | {keys.alive_agent(i) for i in range(1, self.scenario.robots.count + 1)}
        if self.scenario.ros2_adapter:
            expected.add(keys.alive_ros2)
        present: set[str] = set()
        deadline = time.monotonic() + self.wait
        while expected - present:
            for key, alive in watch.drain():
                (present.add if alive else present.discard)(key)
            for child in self.launcher.exited():
                raise RunError(f"{child.name} exited with code {child.code} before the start: {child.last_line}")
            if self.user_stopped:
                raise KeyboardInterrupt  # `zenfdi run: interrupted`, exit code 130, as at any other moment
            if self.stop:
                raise RunError(f"interrupted ({self.stop.reason}) while waiting for the processes")
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(k.rsplit("@alive/", 1)[-1] for k in expected - present))
                raise RunError(
                    f"expected every process to declare its liveliness within {self.wait:.0f} s but {missing} did not"
                )
            watch.wait(0.1)

    def _release_start(self) -> float:
        self.start_wall = start_wall = time.time() + self.scenario.emulator.start_delay
        start = msg.encode(msg.Start(start_wall=start_wall, run=self.run_id))
        for _ in range(START_REPEATS):
            self.bus.publish(self.keys.start, start)
            time.sleep(0.05)
        log.info(
            "all %d processes ready; t = 0 at %s (in %.1f s), the run ends at %s",
            self.scenario.robots.count + 1,
            clock(start_wall),
            self.scenario.emulator.start_delay,
            clock(start_wall + self.scenario.duration, date=False),
        )
        return start_wall

    def _record(self, recorder: Recorder, watch: AliveWatch, start_wall: float) -> None:
        """Until the end of the run (or the stop flag): record, forward injections, watch liveliness,
        checkpoint the traces."""
        end_wall = start_wall + self.scenario.duration
        next_checkpoint = start_wall + CHECKPOINT_EVERY
        status = StatusLine(self.status_stream)
        expected = self.scenario.robots.count + 1
        try:
            while time.time() < end_wall + 0.2 and not self.stop:
                recorder.poll()
                for key, payload in self.desk.take_outbox():
                    self.bus.publish(key, payload)
                self._watch_liveliness(watch, end_wall)
                now = time.time()
                if now > next_checkpoint:
                    recorder.spool_traces()
                    next_checkpoint += CHECKPOINT_EVERY
                if status.due(now):
                    alive = expected - len({e.robot for e in self.lost} - {e.robot for e in self.rejoined})
                    alive -= self.plant_lost
                    text = status_text(
                        min(max(0.0, now - start_wall), self.scenario.duration),
                        self.scenario.duration,
                        recorder.flagged_by_robot(),
                        sum(recorder.late_ticks.values()),
                        sum(recorder.link_alarms_up.values()),
                        alive,
                        expected,
                        raised=recorder.raised_count(),
                    )
                    status.show(text, now)
                self.stop.wait(POLL_PERIOD)
        finally:
            status.close()

    def _watch_liveliness(self, watch: AliveWatch, end_wall: float) -> None:
        for key, alive in watch.drain():
            robot = robot_of(key) if "/agent/" in key else None
            now = round(self.run_time() or 0.0, 3)
            if alive:
                if robot is not None and any(entry.robot == robot for entry in self.lost):
                    self.rejoined.append(LostAgent(robot=robot, t=now))
                    log.info("agent %d back at t = %s s", robot, now)
                continue
            if time.time() >= end_wall - self.scenario.agent_dt:
                continue  # tokens going away at the end of the run are processes ending normally
            if robot is not None:
                self.lost.append(LostAgent(robot=robot, t=now))
                log.warning("agent %d lost at t = %s s", robot, now)
                if self.scenario.emulator.on_agent_loss == "stop":
                    self.stop.set(f"agent {robot} lost")
            elif key == self.keys.alive_plant:
                log.warning("plant lost at t = %s s", now)
                self.plant_lost = 1
                self.stop.set("plant lost")

    def _loss_timeline(self) -> list[dict[str, Any]]:
        return [{"t": entry.t, "what": "agent_lost", "robot": entry.robot} for entry in self.lost]

    def _collect_statistics(self, recorder: Recorder) -> None:
        """Wait (bounded) for the final statistics of every process still alive."""
        lost = {entry.robot for entry in self.lost} - {entry.robot for entry in self.rejoined}
        expected = set(range(1, self.scenario.robots.count + 1)) - lost
        count = self.scenario.robots.count
        wait = STOP_WAIT_S + STOP_WAIT_PER_ROBOT_S * count if self.user_stopped else 3.0 + 0.05 * count
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            recorder.poll()
            if expected <= set(recorder.agent_stats) and recorder.plant_stats is not None:
                return
            time.sleep(POLL_PERIOD)


def timing_statistics(agents: dict[int, AgentStats], wall: float) -> Timing:
    """How the agents kept their deadlines, and the CPU the run took (children and this process)."""
    loops = {r: s.loop for r, s in sorted(agents.items()) if s.loop is not None}
    scheduled = sum(loop.scheduled for loop in loops.values())
    missed = {str(r): loop.missed for r, loop in loops.items()}
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    me = resource.getrusage(resource.RUSAGE_SELF)
    return Timing(
        wall_s=wall,
        missed_ticks=missed,
        missed_tick_fraction=(sum(missed.values()) / scheduled) if scheduled else None,
        agent_cpu_per_tick_s={str(r): loop.cpu_per_step_s for r, loop in loops.items()},
        cpu_s=CpuSeconds(
            children=children.ru_utime + children.ru_stime,
            orchestrator=me.ru_utime + me.ru_stime,
        ),
    )
