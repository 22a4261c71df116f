"""A user's stop (SIGINT, SIGTERM) to the orchestrator of a live run is acted on at every moment of the
run: during the start-up, in the middle, and during the final write (issue 20, item 5). Each test waits
for the moment by an event of the run, sends the signal, and measures the time to the orchestrator's
exit and to the end of every process it spawned. The bound checked here is generous (it proves the
signal was acted on: the runs last a minute otherwise); the 1 s (N = 5) and 3 s (N = 100) figures are
bench/stop.py's."""

from __future__ import annotations

import json
import signal
import time

import pytest

from tests.live.test_acl_live import SCENARIO
from tests.support.processes import Zenfdi, pid_alive, wait_until
from zenfdi.orchestrator.run.status import START_LOG, wall_of

pytestmark = pytest.mark.integration

ACTED_WITHIN_S = 10.0  # s: far above the 1 s measured, far below the 60 s the run would go on for


def stopped(run: Zenfdi, children: dict[str, int], sig: int) -> tuple[int, float]:
    """Send ``sig`` now; (exit code, s until the orchestrator and every child are gone)."""
    sent = time.monotonic()
    run.signal(sig)
    code = run.process.wait(timeout=60)
    assert wait_until(lambda: not any(pid_alive(p) for p in children.values()), timeout=30)
    took = time.monotonic() - sent
    run.expect_end()
    return code, took


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_during_the_start_up_ends_everything_at_once(tmp_path, processes, sig):
    out = tmp_path / "run"
    run = Zenfdi("run", SCENARIO, "--out", str(out), "--no-figures", registry=processes)
    children = run.child_pids()  # spawned, not started yet
    code, took = stopped(run, children, sig)
    print(f"{signal.Signals(sig).name} at start-up: everything gone in {took:.2f} s")
    assert code == 130 and took < ACTED_WITHIN_S, (code, took, run.lines[-5:])
    assert run.lines[-1] == "zenfdi run: interrupted", run.lines[-5:]
    assert not out.exists() and not list(tmp_path.glob(".run.partial-*"))  # nothing recorded, nothing left


def test_a_stop_in_the_middle_keeps_what_was_recorded(tmp_path, processes):
    out = tmp_path / "run"
    run = Zenfdi("run", SCENARIO, "--out", str(out), "--no-figures", registry=processes)
    children = run.child_pids()
    start_wall = wall_of(run.expect(START_LOG, 120).group(1))
    assert wait_until(lambda: time.time() > start_wall + 2.0, timeout=30)  # 2 s of run time
    code, took = stopped(run, children, signal.SIGINT)
    print(f"SIGINT at t = 2 s: everything gone in {took:.2f} s")
    assert code == 130 and took < ACTED_WITHIN_S, (code, took)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] == "SIGINT" and 1.5 < summary["recorded_until"] < 30.0
    assert set(summary["agents"]) == {"1", "2", "3", "4", "5"}  # every final report came in time


def test_a_stop_during_the_final_write_leaves_complete_results(tmp_path, processes):
    out = tmp_path / "run"
    run = Zenfdi(
        "run", SCENARIO, "--out", str(out), "--log-level", "debug", "--set", "duration=3", "--set", "faults=[]",
        registry=processes,
    )  # fmt: skip
    children = run.child_pids()
    run.expect(r"end: traces written", 180)  # the run is over: summary and figures being written
    code, took = stopped(run, children, signal.SIGINT)
    print(f"SIGINT during the final write: everything gone in {took:.2f} s")
    assert code in (0, 130) and took < ACTED_WITHIN_S, (code, took)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recorded_until"] > 2.9 and set(summary["agents"]) == {"1", "2", "3", "4", "5"}
