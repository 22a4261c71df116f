"""The orchestrator's logic on the in-memory bus, its processes as threads: gating on liveliness,
start, stop, loss of an agent, injection and scoring — without Zenoh or child processes."""

from __future__ import annotations

import io
import logging
import re
import threading
import time
import unittest.mock

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support.threads import ThreadLauncher
from zenfdi.bus.memory import MemoryBus
from zenfdi.errors import RunError
from zenfdi.orchestrator.results.summary import read_summary
from zenfdi.orchestrator.run import status as status_module
from zenfdi.orchestrator.run.orchestrator import Orchestrator
from zenfdi.orchestrator.run.status import StatusLine, status_text
from zenfdi.shell import StopFlag
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys

# a small box (small initial error bound, so thresholds settle within a second) and a big fault
FAST = {"robots__placement__size": [0.1, 0.1], "duration": 3.0}
BIG_FAULT = [{"robot": 3, "kind": "additive", "vector": [3.0, 3.0], "start": 1.0}]


def orchestrate(tmp_path, launcher_options=None, stop=None, **overrides):
    bus = MemoryBus(clock=time.time)
    scenario = scenario_variant(**{**FAST, **overrides})
    launcher = ThreadLauncher(bus, **(launcher_options or {}))
    stop = StopFlag() if stop is None else stop
    orchestrator = Orchestrator(scenario, tmp_path, bus, launcher, "threads", stop, wait=10.0, figures=False)
    return orchestrator, launcher, bus


def test_a_run_on_the_memory_bus_starts_records_and_scores(tmp_path):
    orchestrator, launcher, _ = orchestrate(tmp_path, faults=BIG_FAULT)
    summary = orchestrator.run()
    assert summary.runner == "emulator" and summary.interrupted is None
    assert summary.faults[0].detected_by_all, summary.faults[0].detected_by
    assert summary.false_alarms == []
    assert set(summary.agents) == {"1", "2", "3", "4", "5"} and summary.plant is not None
    assert summary.recorded_until > 2.9  # every agent ran to the end
    assert all(role.error is None for role in launcher.roles.values())
    assert read_summary(tmp_path / "summary.json") == summary


def test_the_start_waits_for_every_process_and_names_the_missing_one(tmp_path):
    orchestrator, _, _ = orchestrate(tmp_path, launcher_options={"skip": ("agent-4",)})
    orchestrator.wait = 1.0
    # 4 never shows up, and 2 and 5, which hear 4, never get its initial estimate: none of them is ready
    with pytest.raises(RunError, match=r"within 1 s but agent/2, agent/4, agent/5 did not$"):
        orchestrator.run()


def test_a_process_that_ends_before_the_start_fails_the_run_with_its_reason(tmp_path):
    # robot 9 in a 5-robot team: the agent refuses to start, and the orchestrator says why
    class Misnumbered(ThreadLauncher):
        def launch(self, run_id, robots):
            return super().launch(run_id, 9)

    bus = MemoryBus(clock=time.time)
    orchestrator = Orchestrator(scenario_variant(**FAST), tmp_path, bus, Misnumbered(bus), "threads", StopFlag())
    with pytest.raises(
        RunError, match=r"agent-\d exited with code 1 before the start: --robot: expected a robot in 1..5"
    ):
        orchestrator.run()


def test_a_lost_agent_is_reported_and_the_run_goes_on(tmp_path):
    orchestrator, launcher, bus = orchestrate(tmp_path, duration=3.0)
    telemetry = bus.subscribe("zenfdi/threads/telemetry/3")
    killer = threading.Thread(target=_kill_after_first_second, args=(launcher, telemetry, "agent-3"), daemon=True)
    killer.start()
    summary = orchestrator.run()
    assert [entry.robot for entry in summary.lost_agents] == [3]
    assert 1.0 <= summary.lost_agents[0].t < 2.5
    assert summary.interrupted is None and summary.recorded_until > 2.9
    assert any(e.what == "command_timeout" and e.robot == 3 for e in summary.plant_events)


def test_on_agent_loss_stop_ends_the_run(tmp_path):
    orchestrator, launcher, bus = orchestrate(tmp_path, duration=30.0, emulator__on_agent_loss="stop")
    telemetry = bus.subscribe("zenfdi/threads/telemetry/2")
    threading.Thread(target=_kill_after_first_second, args=(launcher, telemetry, "agent-2"), daemon=True).start()
    summary = orchestrator.run()
    assert summary.interrupted == "agent 2 lost" and summary.recorded_until < 5.0


def test_the_stop_flag_ends_the_run_and_every_process_hears_the_stop(tmp_path):
    stop = StopFlag()
    orchestrator, launcher, bus = orchestrate(tmp_path, stop=stop, duration=30.0)
    telemetry = bus.subscribe("zenfdi/threads/telemetry/1")
    threading.Thread(target=_stop_after_first_second, args=(stop, telemetry), daemon=True).start()
    summary = orchestrator.run()
    assert summary.interrupted == "SIGINT" and summary.recorded_until < 5.0
    stopped_by = {name: role.result.loop.stopped_by for name, role in launcher.roles.items()}
    assert set(stopped_by.values()) == {"stop message"}, stopped_by


def _first_telemetry_after(subscription, t: float, timeout: float = 20.0) -> None:
    """Block until a telemetry batch of run time >= t arrives (the event a test acts on)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for _key, payload, _ in subscription.drain():
            batch = msg.decode(msg.AgentTelemetry, payload, msg.Expect.any_robot(5))
            if batch.time[-1] >= t:
                return
        time.sleep(0.01)
    raise AssertionError(f"no telemetry of t >= {t} within {timeout} s")


def _kill_after_first_second(launcher: ThreadLauncher, subscription, name: str) -> None:
    _first_telemetry_after(subscription, 1.0)
    launcher.kill(name)


def _stop_after_first_second(stop: StopFlag, subscription) -> None:
    _first_telemetry_after(subscription, 1.0)
    stop.set("SIGINT")


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_status_line_shows_run_time_flagged_robots_and_processes_on_a_terminal_only(tmp_path):
    terminal = Terminal()
    orchestrator, _, _ = orchestrate(tmp_path, faults=BIG_FAULT)
    orchestrator.status_stream = terminal
    orchestrator.run()
    lines = [line for line in terminal.getvalue().split("\r\x1b[2K") if line]
    assert lines and all("/3.0 s" in line and "alive 6/6" in line for line in lines), lines
    assert any("flagged: 3 by" in line for line in lines), lines  # the fault from t = 1 s is seen live
    assert lines[0].split("|")[1].strip() == "flagged: none"

    quiet = io.StringIO()  # not a terminal: nothing rewritten in place, a progress line logged instead
    status = StatusLine(quiet)
    status.show(status_text(1.0, 3.0, {3: 5}, 0, 0, 6, 6), now=1.0)
    status.close()
    assert quiet.getvalue() == ""


def test_off_a_terminal_the_run_logs_a_progress_line_every_few_seconds_with_times_a_person_reads(tmp_path):
    orchestrator, _, _ = orchestrate(tmp_path, faults=BIG_FAULT)
    orchestrator.status_stream = io.StringIO()
    records: list[logging.LogRecord] = []
    catcher = logging.Handler()
    catcher.emit = records.append  # type: ignore[method-assign]
    root = logging.getLogger("zenfdi")
    root.addHandler(catcher)
    level = root.level
    root.setLevel(logging.INFO)
    try:
        with unittest.mock.patch.object(status_module, "LOG_EVERY", 1.0):
            orchestrator.run()
    finally:
        root.removeHandler(catcher)
        root.setLevel(level)
    progress = [r.getMessage() for r in records if r.name == status_module.__name__]
    assert 2 <= len(progress) <= 5, progress  # every second of a 3 s run (the first at t = 0)
    assert all("/3.0 s" in line and "late ticks" in line and "alarms raised" in line for line in progress)
    assert "alarms raised 0" in progress[0] and "alarms raised 0" not in progress[-1]  # the fault from t = 1 s
    ready = next(r.getMessage() for r in records if "t = 0 at" in r.getMessage())
    found = re.search(status_module.START_LOG, ready)  # a clock time, not Unix seconds
    assert found and abs(status_module.wall_of(found.group(1)) - orchestrator.start_wall) < 1e-3, ready


@pytest.mark.parametrize("poses", ["ticks", "steps"])
def test_the_plant_sends_the_poses_the_agents_use_or_every_step(tmp_path, poses):
    # plant at 4x the agent rate: "ticks" sends only the poses stamped on the agents' grid (the newest
    # at or before a tick, the one an agent uses), "steps" one after every plant step
    orchestrator, _, bus = orchestrate(tmp_path, duration=1.0, plant__rate=200.0, agents__rate=50.0, plant__poses=poses)
    sent = bus.subscribe(Keys("threads").pose(2), depth=10_000)
    summary = orchestrator.run()
    assert summary.interrupted is None
    stamps = sorted({msg.decode(msg.Pose, payload, msg.Expect.process(5)).header.t for _k, payload, _r in sent.drain()})
    in_periods = [round(t / 0.02, 6) for t in stamps]
    on_grid = [p == round(p) for p in in_periods]
    if poses == "ticks":
        # a step a whole plant period late jumps over a tick and sends its pose all the same, stamped
        # at its own end (plant/process.py): off the grid there, and only there
        loop = summary.plant.loop if summary.plant else None
        assert loop is not None and sum(skipped for _run, skipped in loop.skips) == loop.missed, loop  # all listed
        late = {round((run + 1) * 0.005, 9) for run, _behind in loop.skips}
        off_grid = [t for t, on in zip(stamps, on_grid, strict=True) if not on]
        assert all(round(t, 9) in late for t in off_grid) and len(stamps) >= 45, (stamps, loop.skips)
    else:
        assert on_grid.count(False) > 2 * on_grid.count(True) and len(stamps) >= 180, stamps


def test_the_teams_telemetry_batches_leave_on_different_ticks(tmp_path):
    # robot i's first batch holds 1 + (i - 1) mod 5 ticks, every later one 5: at most a fifth of the
    # team sends a batch on any tick, instead of everyone on the same one
    orchestrator, _, bus = orchestrate(tmp_path, duration=1.0)
    keys = Keys("threads")
    subscriptions = {i: bus.subscribe(keys.telemetry(i), depth=1000) for i in range(1, 6)}
    assert orchestrator.run().interrupted is None
    for i, subscription in subscriptions.items():
        batches = [msg.decode(msg.AgentTelemetry, p, msg.Expect.robot(5, i)) for _k, p, _r in subscription.drain()]
        sizes = [len(batch.time) for batch in batches]
        assert sizes[0] == i and set(sizes[1:-1]) == {5}, (i, sizes)
        assert np.array_equal(np.concatenate([b.time for b in batches]), np.arange(sum(sizes)) * 0.02)
