"""The memory and disk a run needs: refused with one line when this host cannot hold it, the same at
``--check`` as at a real start, and an estimate that errs on the high side of what a run really takes."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import CONFIGS
from tests.support.processes import ROOT
from zenfdi.agents.thresholds.age import admit
from zenfdi.errors import RunError
from zenfdi.orchestrator.run.footprint import GIB, check_footprint, estimate
from zenfdi.scenario import load_scenario

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
RING = {"graph": {"kind": "ring"}, "faults": [], "agents.rate": 10.0}


def zenfdi(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "zenfdi", *args], cwd=ROOT, capture_output=True, text=True, timeout=120, check=False
    )


def test_a_host_too_small_is_told_what_the_run_needs_and_what_it_has(tmp_path):
    scenario = load_scenario(SCENARIO, overrides={**RING, "robots.count": 100, "duration": 600.0})
    age = admit(scenario, "lockstep")
    need = estimate(scenario, "lockstep", age)
    with pytest.raises(RunError, match=r"^memory: expected a run this host can hold \(1\.0 GiB available\) but"):
        check_footprint(scenario, "lockstep", age, memory=GIB)
    with pytest.raises(RunError, match=r"^--out: expected room for the traces \(0\.0 GiB free under"):
        check_footprint(scenario, "lockstep", age, tmp_path, memory=need.memory * 2, disk=10**6)
    assert check_footprint(scenario, "lockstep", age, tmp_path, memory=need.memory * 2, disk=need.disk * 2) == need


def test_the_emulator_counts_its_agents_only_when_it_launches_them():
    scenario = load_scenario(SCENARIO, overrides={**RING, "robots.count": 50, "duration": 600.0})
    age = admit(scenario, "emulator")
    here, elsewhere = estimate(scenario, "emulator", age), estimate(scenario, "emulator", age, agents_here=False)
    assert elsewhere.tables == 0 and here.memory > elsewhere.memory and here.disk == elsewhere.disk


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_check_and_a_real_start_refuse_a_run_too_big_for_this_host_alike(tmp_path, command):
    huge = ["--set", "robots.count=200", "--set", "duration=86400", "--set", "graph={kind: ring}", "--set", "faults=[]"]
    checked = zenfdi(command, SCENARIO, "--out", str(tmp_path / "a"), "--check", *huge)
    started = zenfdi(command, SCENARIO, "--out", str(tmp_path / "b"), *huge)
    assert checked.returncode == started.returncode == 2
    available = re.compile(r"\(\d+\.\d GiB available\)")  # what this host has moves from one call to the next
    assert available.sub("", checked.stderr) == available.sub("", started.stderr)
    assert len(checked.stderr.splitlines()) == 1 and "memory: expected a run this host can hold" in checked.stderr
    assert not (tmp_path / "b").exists()


def test_the_estimate_is_above_what_a_lockstep_run_takes(tmp_path):
    overrides = ["--set", "robots.count=40", "--set", "duration=120", "--set", "graph={kind: ring}"]
    overrides += ["--set", "faults=[]", "--set", "agents.rate=10", "--set", "thresholds.mode=paper"]
    argv = [sys.executable, "-m", "zenfdi", "simulate", SCENARIO, "--out", str(tmp_path / "out"), "--no-figures"]
    measure = (  # a fresh parent whose only child is the run: its children's peak RSS is the run's
        "import resource, subprocess, sys; done = subprocess.run(sys.argv[1:]); "
        "print(done.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    done = subprocess.run(
        [sys.executable, "-c", measure, *argv, *overrides], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    code, peak_kib = (int(word) for word in done.stdout.split()[-2:])
    assert code == 0, done.stderr
    scenario = load_scenario(
        SCENARIO, overrides={**RING, "robots.count": 40, "duration": 120.0, "thresholds.mode": "paper"}
    )
    need = estimate(scenario, "lockstep", admit(scenario, "lockstep"))
    assert 0 < peak_kib * 1024 < need.memory  # Linux reports KiB
    written = sum(p.stat().st_size for p in (tmp_path / "out" / "traces").iterdir())
    assert written < need.disk
