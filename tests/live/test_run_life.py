"""The edges of a run's life (issue 20, items 6-9): one owner per results folder, folders one cannot
write in or rename onto, faults injected in the past or ended twice, and the private credentials of a
run that crashed. Each test does the bad thing for real (two runs at once, kill -9, a read-only mount
in a mount namespace of its own)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import scenario_variant
from tests.live.test_robustness import QUICK, SCENARIO, one_line_error, zenfdi
from tests.support.processes import ROOT, Zenfdi, pid_alive, wait_until
from zenfdi.claims import Claim, claim_of, remove_abandoned
from zenfdi.errors import RunError
from zenfdi.orchestrator.run.folders import ResultsFolder
from zenfdi.orchestrator.run.inject import InjectionDesk
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys

ROOT_ONLY = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("unshare") is None, reason="mount namespaces need root and unshare"
)


# --- one owner per results folder ------------------------------------------------------------------

LONG = ["--set", "duration=300"]  # lockstep, 5-10 s: long enough for two more commands to start meanwhile


def test_a_second_run_on_the_same_folder_is_refused_at_start_and_the_first_finishes_untouched(tmp_path):
    out = tmp_path / "out"
    first = subprocess.Popen(
        [sys.executable, "-m", "zenfdi", "simulate", SCENARIO, "--out", str(out), "--no-figures", *LONG],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert wait_until(lambda: any(tmp_path.glob(".out.partial-*/alarms.jsonl")), timeout=60)  # it writes
        second = zenfdi("simulate", SCENARIO, "--out", str(out), *QUICK)
        error = one_line_error(second)
        assert f"process {first.pid} is writing to {out}" in error, error
        forced = one_line_error(zenfdi("simulate", SCENARIO, "--out", str(out), "--force", *QUICK))
        assert "is writing to" in forced
    finally:
        printed, errors = first.communicate(timeout=180)
    assert first.returncode == 0, errors
    assert f"results in {out}" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["duration"] == 300.0  # the first run's results, whole
    assert not list(tmp_path.glob(".out.*"))  # no partial folder, no claim file left


def test_a_claim_ends_with_its_process_even_killed(tmp_path):
    path = tmp_path / ".out.claim"
    hold = f"from pathlib import Path; from zenfdi.claims import Claim; c = Claim.take(Path({str(path)!r}))"
    holder = subprocess.Popen(
        [sys.executable, "-c", f"{hold}; print(c is not None, flush=True); input()"],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert holder.stdout is not None and holder.stdout.readline().strip() == "True"
    assert Claim.take(path) is None  # held
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    claim = Claim.take(path)  # the kernel let go of it with the process; the file left behind claims nothing
    assert claim is not None
    claim.release()
    assert not path.exists()


# --- where results cannot go ---------------------------------------------------------------------


def on_a_tmpfs(mount, options: str, out: str, then: str = "") -> subprocess.CompletedProcess[str]:
    """``zenfdi simulate --out OUT`` in a mount namespace of its own where ``mount`` is a fresh tmpfs
    (gone with the namespace, whatever happens), then the shell command ``then`` there."""
    mount.mkdir()
    script = (
        f"mount -t tmpfs -o {options} tmpfs {mount} && "
        f"{sys.executable} -m zenfdi simulate {SCENARIO} --out {out} {' '.join(QUICK)}{then}"
    )
    return subprocess.run(["unshare", "-m", "sh", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)


@ROOT_ONLY
def test_a_read_only_file_system_is_refused_in_one_line_before_the_run(tmp_path):
    mount = tmp_path / "ro"
    result = on_a_tmpfs(mount, "ro,size=1m", f"{mount}/results")
    error = one_line_error(result)
    assert "read-only file system" in error and str(mount) in error, error


@ROOT_ONLY
def test_an_empty_mount_point_as_out_gets_the_results_inside_it(tmp_path):
    mount = tmp_path / "mounted"
    result = on_a_tmpfs(mount, "size=64m", str(mount), then=f" && ls -A {mount}")
    assert result.returncode == 0, result.stderr
    listed = result.stdout.strip().splitlines()[-4:]
    assert "summary.json" in listed and not any(".partial-" in name for name in listed), result.stdout


def test_a_final_move_that_fails_keeps_the_results_and_says_where(tmp_path, monkeypatch):
    folder = ResultsFolder(tmp_path / "out")

    def fail() -> None:
        raise OSError(16, "Device or resource busy")

    monkeypatch.setattr(folder, "commit", fail)
    with (
        pytest.raises(RunError, match=r"could not be moved to .*out \(Device or resource busy\); they are complete in"),
        folder as work,
    ):
        (work / "summary.json").write_text("{}")
    assert (folder.work / "summary.json").exists() and not (tmp_path / "out").exists()
    assert Claim.take(tmp_path / ".out.claim") is not None  # the claim went with the run


# --- faults in the past, ended twice --------------------------------------------------------------


def desk_at(now: float) -> InjectionDesk:
    scenario = scenario_variant(
        duration=60.0, faults=[{"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 20.0}]
    )
    return InjectionDesk(scenario, Keys("life"), lambda: now)


def ask(desk: InjectionDesk, **request) -> msg.InjectAnswer:
    return msg.decode(msg.InjectAnswer, desk.handle(msg.encode(msg.InjectRequest(**request))), msg.Expect.process(0))


def test_a_fault_injected_with_a_past_start_acts_and_is_scored_from_now():
    desk = desk_at(15.0)
    answer = ask(desk, action="fault", entry={"robot": 2, "kind": "stop", "start": 2.0})
    assert answer.ok and "was past: applied from now" in answer.message, answer.message
    assert desk.faults[-1].start == 15.0  # what the plant applied, and what is scored
    refused = ask(desk, action="fault", entry={"robot": 2, "kind": "stop", "start": 2.0, "end": 10.0})
    assert not refused.ok and "after now" in refused.message
    assert len(desk.faults) == 2


def test_a_fault_ended_twice_or_before_it_began_is_refused_and_its_end_stays():
    desk = desk_at(25.0)
    assert ask(desk, action="end_fault", index=0).ok
    desk.clock = lambda: 30.0
    again = ask(desk, action="end_fault", index=0)
    assert not again.ok and "ended already at t = 25.0 s" in again.message
    assert desk.faults[0].end == 25.0  # the recorded end (and time_to_clear) did not move
    ask(desk, action="fault", entry={"robot": 1, "kind": "stop", "start": 40.0})
    early = ask(desk, action="end_fault", index=1)
    assert not early.ok and "has not begun" in early.message
    assert [e["what"] for e in desk.timeline] == ["fault_ended", "fault_injected"]


# --- the private credentials of a crashed run -----------------------------------------------------


@pytest.mark.integration
def test_the_credentials_of_a_crashed_run_are_removed_at_the_next_run_saying_so(tmp_path, processes, monkeypatch):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))  # the runs' private folders go here, away from other runs
    run = Zenfdi("run", SCENARIO, "--out", str(tmp_path / "out"), "--no-figures", registry=processes)
    children = run.child_pids()
    run.expect(r"t = 0 at", 120)
    (folder,) = (p for p in scratch.glob("zenfdi-acl-*") if p.is_dir())
    assert claim_of(folder).is_file() and any(folder.rglob("*users*"))
    old = time.time() - 60
    os.utime(folder, (old, old))
    assert remove_abandoned("zenfdi-acl-", "credentials", scratch) == [] and folder.exists()  # alive: kept
    run.signal(signal.SIGKILL)
    run.process.wait(timeout=30)
    assert wait_until(lambda: not any(pid_alive(p) for p in children.values()), timeout=30)
    assert folder.exists()  # what kill -9 leaves behind: every password of the run
    os.utime(folder, (old, old))
    nxt = Zenfdi("run", SCENARIO, "--out", str(tmp_path / "next"), *QUICK, registry=processes)
    assert nxt.wait(timeout=180) == 0, nxt.lines[-10:]
    assert any(f"credentials folder of a run that ended without cleaning up: {folder}" in line for line in nxt.lines)
    assert not list(scratch.glob("zenfdi-acl-*"))  # neither it, nor its claim, nor the next run's own left
