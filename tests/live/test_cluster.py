"""Campaigns on a Dask cluster: a real ``dask scheduler`` and two ``dask worker`` processes on loopback.

The scheduler runs with ``allowed-failures: 0``, so that a worker lost mid-run reaches the campaign
client at once (as ``KilledWorker``) and the client's own single retry is what is tested. Every
cluster is torn down by PID even when a test fails, and checked for leftovers: no process of the
cluster or of a run may remain, and none may have to be killed.
"""

from __future__ import annotations

import contextlib
import csv
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
import yaml

from tests.conftest import CONFIGS
from tests.support.processes import Zenfdi, pid_alive, reap, wait_until
from zenfdi.cli import main
from zenfdi.orchestrator.campaign.cluster import job_for
from zenfdi.orchestrator.campaign.loopback import LoopbackCluster
from zenfdi.orchestrator.campaign.spec import load_campaign
from zenfdi.orchestrator.campaign.worker_task import CALIBRATION_NAME

pytestmark = pytest.mark.integration


def worker_process(cluster: LoopbackCluster, index: int) -> psutil.Process:
    """The process where worker ``index`` of ``cluster`` runs its tasks: the nanny's child."""
    nanny = psutil.Process(cluster.workers[index].pid)
    children = [c for c in nanny.children() if "resource_tracker" not in " ".join(c.cmdline())]
    assert len(children) == 1, f"worker w{index}: expected one worker process under its nanny but found {children}"
    return children[0]


SHORT_FAULTS = [
    {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 10.0},
    {"robot": 2, "kind": "stop", "start": 12.0},
]


@contextlib.contextmanager
def loopback_cluster(folder: Path) -> Iterator[LoopbackCluster]:
    cluster = LoopbackCluster(folder, workers=2, env={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})
    try:
        yield cluster.start()
    finally:
        killed = cluster.stop()
        left = reap(cluster.pids())
        strays = [p.pid for p in psutil.process_iter(["cmdline"]) if str(folder) in " ".join(p.info["cmdline"] or [])]
        reap(strays)
        shutil.rmtree(folder, ignore_errors=True)
    assert not killed and not left and not strays, f"killed {killed}, left {left}, strays {strays}"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LoopbackCluster]:
    with loopback_cluster(tmp_path_factory.mktemp("cluster")) as running:
        yield running


def write_campaign(folder: Path, name: str, **spec: object) -> str:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, "base": str(CONFIGS / "paper-simulation.yaml"), **spec}))
    return str(path)


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """A 4-run lockstep campaign (the calibrated mode ships its calibration file) and its local results."""
    folder = tmp_path_factory.mktemp("lockstep")
    campaign = write_campaign(
        folder,
        "modes",
        runner="lockstep",
        seeds=[0, 1],
        set={"duration": 26.0, "thresholds.calibration": "paper-simulation.calibration.json"},
        sweep={"thresholds.mode": ["exact", "calibrated"]},
        margins=[1.0, 1.5],
    )
    assert main(["campaign", campaign, "--out", str(folder / "local"), "--jobs", "2"]) == 0
    return campaign, folder / "local"


def files_of(folder: Path) -> dict[str, bytes]:
    """Every file's bytes; a run.mcap (stamped with the wall-clock time of its run) by its presence only."""
    return {
        p.relative_to(folder).as_posix(): b"" if p.name == "run.mcap" else p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def runs_on(worker: psutil.Process) -> list[psutil.Process]:
    """The supervised runs a worker process is running now."""
    found = []
    for child in worker.children():
        with contextlib.suppress(psutil.NoSuchProcess):
            if "zenfdi.processes.supervise" in " ".join(child.cmdline()):
                found.append(child)
    return found


def test_a_lockstep_campaign_on_the_cluster_gives_the_local_results(cluster, lockstep, tmp_path, capsys):
    campaign, local = lockstep
    out = tmp_path / "cluster"
    assert main(["campaign", campaign, "--out", str(out), "--scheduler", cluster.address]) == 0
    assert "4 runs (4 run now), 0 failed" in capsys.readouterr().out
    assert (out / "campaign.csv").read_text() == (local / "campaign.csv").read_text()
    assert files_of(out / "runs") == files_of(local / "runs")  # summaries, alarms, scenarios, traces: byte for byte
    assert (out / "report.md").read_text() == (local / "report.md").read_text()
    rows = list(csv.DictReader((out / "campaign.csv").open()))
    assert {r["threshold"] for r in rows} == {"exact", "calibrated"}
    assert main(["campaign", campaign, "--out", str(out), "--scheduler", cluster.address]) == 0
    assert "4 runs (0 run now)" in capsys.readouterr().out


def test_a_run_that_fails_on_a_worker_is_tried_twice_then_listed_with_its_error(cluster, tmp_path, capsys, monkeypatch):
    # a failure only the worker can see: the run outlives the wall time the worker allows it (a
    # mismatched input never gets this far, the campaign's validation refuses it before any worker)
    from zenfdi.orchestrator.campaign import cluster as cluster_module

    monkeypatch.setattr(cluster_module, "RUN_TIMEOUT_BASE_S", 0.0)
    monkeypatch.setattr(cluster_module, "RUN_TIMEOUT_PER_SCENARIO_S", 1e-3)
    campaign = write_campaign(tmp_path, "slow", runner="lockstep", set={"duration": 6.0})
    out = tmp_path / "out"
    assert main(["campaign", campaign, "--out", str(out), "--scheduler", cluster.address]) == 1
    captured = capsys.readouterr()
    assert "1 runs (1 run now), 1 failed" in captured.out
    failed = [line for line in (captured.out + captured.err).splitlines() if line.startswith("failed: ")]
    assert len(failed) == 1 and "did not finish within 0 s" in failed[0] and "(after 2 attempts)" in failed[0], failed
    assert captured.err.count("running it once more") == 1
    assert not list((out / "runs").glob("*/seed-*"))


def test_a_mismatched_calibration_is_refused_before_any_worker_runs(cluster, tmp_path, capsys):
    calibrated_at_50_hz_run_at_25 = {
        "duration": 6.0,
        "thresholds.mode": "calibrated",
        "thresholds.calibration": "paper-simulation.calibration.json",
        "agents.rate": 25.0,
    }
    campaign = write_campaign(tmp_path, "mismatched", runner="lockstep", set=calibrated_at_50_hz_run_at_25)
    out = tmp_path / "out"
    assert main(["campaign", campaign, "--out", str(out), "--scheduler", cluster.address]) == 2
    captured = capsys.readouterr()
    assert "was made for agent_rate=50.0 but the scenario has 25.0" in captured.err
    assert not (out / "runs").exists() or not list((out / "runs").glob("*/seed-*"))


def test_an_emulator_campaign_on_the_cluster_detects_the_paper_faults(cluster, tmp_path, capsys):
    campaign = write_campaign(
        tmp_path,
        "emulated",
        runner="emulator",
        seeds=[0, 1],
        set={"duration": 24.0, "faults": SHORT_FAULTS},
        margins=[1.0],
    )
    out = tmp_path / "out"
    assert main(["campaign", campaign, "--out", str(out), "--scheduler", cluster.address, "--no-traces"]) == 0
    assert "2 runs (2 run now), 0 failed" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "campaign.csv").open()))
    assert {(r["seed"], r["fault_robot"]) for r in rows} == {("0", "3"), ("0", "2"), ("1", "3"), ("1", "2")}
    for row in rows:
        assert row["runner"] == "emulator" and row["detected_by_all"] == "True", row
        assert row["isolation_correct"] == "True" and row["false_alarms"] == "0", row
    for folder in (out / "runs" / "p00").glob("seed-*"):
        assert sorted(p.name for p in folder.iterdir()) == ["alarms.jsonl", "scenario.yaml", "summary.json"]


def test_ctrl_c_stops_the_runs_on_the_workers_and_a_rerun_resumes(cluster, lockstep, tmp_path, processes):
    campaign, local = lockstep
    out = tmp_path / "out"
    first = Zenfdi("campaign", campaign, "--out", str(out), "--scheduler", cluster.address, registry=processes)
    workers = [worker_process(cluster, i) for i in range(2)]
    assert wait_until(lambda: all(runs_on(w) for w in workers), 120), first.lines[-10:]
    running = [run for w in workers for run in runs_on(w)]
    assert all(len(runs_on(w)) <= 1 for w in workers)  # one run at a time per worker (runs=1)
    processes.extend(p.pid for run in running for p in [run, *run.children(recursive=True)])
    first.signal(signal.SIGINT)
    assert first.wait(timeout=60) == 130
    assert "finished and kept; rerun the same command to resume" in first.lines[-1]
    assert wait_until(lambda: not any(pid_alive(p) for p in processes), 15), "runs still running on the workers"
    finished = len(list((out / "runs").glob("*/seed-*/summary.json")))
    second = Zenfdi("campaign", campaign, "--out", str(out), "--scheduler", cluster.address, registry=processes)
    assert second.wait(timeout=180) == 0, second.lines[-10:]
    assert f"4 runs ({4 - finished} run now), 0 failed" in "\n".join(second.lines)
    assert (out / "campaign.csv").read_text() == (local / "campaign.csv").read_text()


def test_a_campaign_completes_when_a_worker_is_lost_mid_run(lockstep, tmp_path, processes):
    campaign, local = lockstep
    out = tmp_path / "out"
    with loopback_cluster(tmp_path / "cluster") as own:
        run = Zenfdi("campaign", campaign, "--out", str(out), "--scheduler", own.address, registry=processes)
        worker = worker_process(own, 0)
        assert wait_until(lambda: runs_on(worker), 120), run.lines[-10:]
        doomed = [worker, *worker.children(recursive=True)]  # the worker, its run's supervisor and run
        own.workers[0].send_signal(signal.SIGKILL)  # the whole worker, nanny included: it is gone for good
        assert wait_until(lambda: not any(pid_alive(p.pid) for p in doomed), 15), "the lost worker's run is running"
        assert run.wait(timeout=180) == 0, run.lines[-10:]
    output = "\n".join(run.lines)
    assert "its worker was lost while running it" in output and "running it once more" in output
    assert "4 runs (4 run now), 0 failed" in output
    assert (out / "campaign.csv").read_text() == (local / "campaign.csv").read_text()


# --- without a cluster ----------------------------------------------------------------------------

PARENT = """
import os, signal, subprocess, sys
command = ["sh", "-c", "sleep 60 & echo $!; setsid sleep 60 & echo $!; wait"]
supervisor = [sys.executable, "-m", "zenfdi.processes.supervise", "--parent", str(os.getpid()), "--", *command]
print(subprocess.Popen(supervisor, stdin=subprocess.PIPE).pid, flush=True)
signal.pause()
"""


def test_the_supervisor_ends_the_whole_run_when_its_parent_dies(processes):
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    processes.append(parent.pid)
    assert parent.stdout is not None
    tree = [int(parent.stdout.readline()) for _ in range(3)]  # supervisor, a child, a child in a session of its own
    processes.extend(tree)
    assert all(pid_alive(pid) for pid in tree)
    parent.kill()
    parent.wait()
    assert wait_until(lambda: not any(pid_alive(pid) for pid in tree), 15), [p for p in tree if pid_alive(p)]


def test_the_supervisor_exits_with_the_run_s_code(processes):
    def supervised(script: str) -> int:
        argv = [sys.executable, "-m", "zenfdi.processes.supervise", "--parent", str(os.getpid()), "--", "sh", "-c"]
        supervisor = subprocess.Popen([*argv, script], stdin=subprocess.PIPE)  # open: its end would stop the run
        processes.append(supervisor.pid)
        code = supervisor.wait(timeout=60)
        assert supervisor.stdin is not None
        supervisor.stdin.close()
        return code

    assert supervised("exit 3") == 3
    assert supervised("kill -9 $$") == 128 + signal.SIGKILL


def test_a_worker_gets_the_calibration_file_itself_not_the_client_s_path(tmp_path):
    campaign = write_campaign(
        tmp_path,
        "calibrated",
        set={"thresholds.mode": "calibrated", "thresholds.calibration": "paper-simulation.calibration.json"},
    )
    _, runs = load_campaign(Path(campaign))
    job = job_for(runs[0], "lockstep", traces=False)
    assert job.calibration == (CONFIGS / "paper-simulation.calibration.json").read_bytes()
    assert yaml.safe_load(job.scenario_yaml)["thresholds"]["calibration"] == CALIBRATION_NAME
    assert str(CONFIGS) not in job.scenario_yaml and job.command == "simulate" and not job.traces


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["--no-traces"], "--no-traces: expected with --scheduler"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--jobs", "2"], "--jobs: expected no --jobs with --scheduler"),
        (["--scheduler", "127.0.0.1"], "--scheduler: expected a scheduler address tcp://HOST:PORT but found"),
        (["--scheduler", "tcp://127.0.0.1:port"], "--scheduler: expected a scheduler address tcp://HOST:PORT"),
    ],
)
def test_bad_cluster_arguments_fail_in_one_line_before_any_run(tmp_path, capsys, arguments, named):
    campaign = write_campaign(tmp_path, "tiny", set={"duration": 26.0})
    assert main(["campaign", campaign, "--out", str(tmp_path / "out"), *arguments]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "out" / "runs").exists()
