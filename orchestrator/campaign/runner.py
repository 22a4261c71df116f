"""Fault and network campaigns (``zenfdi campaign``): a base scenario, a grid of sweeps x seeds.

Every grid point and seed is validated before the first run starts. Each run goes to
``DIR/runs/<point>/seed-<s>`` through a temporary folder renamed when the run has finished, so a
killed campaign loses nothing finished and a rerun skips what is done. Then ``DIR/campaign.csv``
(one row per run and fault) and ``DIR/report.md`` with ``DIR/figures/*.png``
(:mod:`zenfdi.orchestrator.campaign.report`). The runs go to a local pool of child processes
(:class:`RunPool`) or, with a scheduler address, to a Dask cluster (:mod:`zenfdi.orchestrator.campaign.cluster`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import yaml

from zenfdi.orchestrator.campaign.forks import LockstepForks
from zenfdi.orchestrator.campaign.resume import check_resume, recorded_campaign
from zenfdi.orchestrator.campaign.spec import CampaignSpec, Run, interruption, load_campaign, run_dir, temporary_run_dir
from zenfdi.processes.forkserver import Forked
from zenfdi.scenario.io import run_input

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CampaignResult:
    """What a campaign did: runs in the grid, run now, failures, rows of campaign.csv."""

    runs: int  # in the grid
    ran: int  # run by this invocation
    failures: list[str]
    rows: int  # in campaign.csv


class Child:
    """A run in flight: a ``python -m zenfdi run`` subprocess (emulator), or a lockstep run forked from
    the campaign's fork server (:mod:`zenfdi.orchestrator.campaign.forks`)."""

    def __init__(self, runner: str, source: Path, out: Path, forks: Callable[[], LockstepForks]) -> None:
        self.output = out.parent / f".output-{out.name}.txt"
        self.process: subprocess.Popen[str] | None = None
        self.forked: Forked | None = None
        if runner == "emulator":
            self.process = subprocess.Popen(
                [sys.executable, "-m", "zenfdi", "run", str(source), "--out", str(out), "--no-figures"],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        else:
            self.forked = forks().start(source, out, self.output)

    def wait(self) -> tuple[int, str]:
        """The exit code and what the run printed (its errors if any)."""
        if self.process is not None:
            printed, errors = self.process.communicate()
            return self.process.returncode, errors or printed
        if self.forked is None:
            return -1, ""
        code = self.forked.wait()
        printed = self.output.read_text() if self.output.exists() else ""
        self.output.unlink(missing_ok=True)
        return code, printed

    def interrupt(self) -> None:
        pid = self.process.pid if self.process is not None else self.forked.pid if self.forked else None
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGINT)


class RunPool:
    """Runs in child processes, ``jobs`` at a time; Ctrl-C interrupts the ones in flight. Emulator runs
    are ``zenfdi run`` subprocesses; lockstep runs are forked from one server process that has imported
    the runner once for the whole campaign."""

    def __init__(self, runner: str, out: Path) -> None:
        self.runner, self.out = runner, out
        self._running: set[Child] = set()
        self._lock = threading.Lock()
        self.interrupted = threading.Event()
        self._server: LockstepForks | None = None

    def _forks(self) -> LockstepForks:
        if self._server is None:
            self._server = LockstepForks()
        return self._server

    def close(self) -> None:
        if self._server is not None:
            self._server.close()

    def execute(self, run: Run) -> str | None:
        """One run, into a temporary folder renamed when it has finished; an error line or None."""
        if self.interrupted.is_set():
            return None
        final = run_dir(self.out, run)
        temporary = temporary_run_dir(self.out, run)
        for leftover in final.parent.glob(f"{temporary.name}*"):  # what an interrupted attempt left
            shutil.rmtree(leftover, ignore_errors=True)
        final.parent.mkdir(parents=True, exist_ok=True)
        source = final.parent / f".input-seed-{run.seed}.yaml"  # outside the run's own --out
        source.write_text(yaml.safe_dump(run_input(run.scenario), sort_keys=False))
        with self._lock:
            if self.interrupted.is_set():
                return None
            child = Child(self.runner, source, temporary, self._forks)
            self._running.add(child)
        try:
            code, printed = child.wait()
        finally:
            with self._lock:
                self._running.discard(child)
        if self.interrupted.is_set():
            return None  # left in its temporary folder: the next campaign run does it again
        if code != 0 or not (temporary / "summary.json").exists():
            lines = printed.strip().splitlines()
            return f"{run.name} seed {run.seed}: exit {code}: {lines[-1] if lines else 'no output'}"
        source.unlink()
        temporary.replace(final)
        return None

    def interrupt(self) -> None:
        self.interrupted.set()
        with self._lock:
            for child in self._running:
                child.interrupt()


def run_campaign(
    path: Path,
    out: Path,
    runner: str | None = None,
    jobs: int | None = None,
    progress: bool = True,
    scheduler: str | None = None,
    traces: bool = True,
) -> CampaignResult:
    """The campaign at ``path`` into ``out``: ``jobs`` local runs at once (default: one per core for lockstep
    runs, which each use one core; one for emulator runs, which use several in real time), or on the Dask ``scheduler``
    (``tcp://HOST:PORT``), there without the traces unless ``traces``."""
    from zenfdi.orchestrator.campaign.report import report, table_rows, write_csv

    spec, runs = load_campaign(path, runner)
    runner = runner or spec.runner
    finished = [(run_dir(out, r), r.scenario) for r in runs]
    check_resume(out, runner, finished, lambda folder: (folder / "summary.json").exists())
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.yaml").write_text(recorded_campaign(spec.model_dump(), runner))
    todo = [r for r in runs if not (run_dir(out, r) / "summary.json").exists()]
    if not todo:
        failures = []
    elif scheduler:
        from zenfdi.orchestrator.campaign.cluster import run_on_cluster

        failures = run_on_cluster(scheduler, spec, runs, todo, runner, out, traces=traces, progress=progress)
    else:
        pool = RunPool(runner, out)
        if jobs is None:
            jobs = len(os.sched_getaffinity(0)) if runner == "lockstep" else 1
        try:
            failures = _run_all(spec, runs, todo, pool, jobs, progress)
        finally:
            pool.close()
    folders = [run_dir(out, r) for r in runs]
    rows = table_rows(runs, folders)
    write_csv(rows, out / "campaign.csv")
    report(spec, runs, folders, rows, out, runner)
    return CampaignResult(runs=len(runs), ran=len(todo), failures=failures, rows=len(rows))


def _run_all(
    spec: CampaignSpec, runs: list[Run], todo: list[Run], pool: RunPool, jobs: int, progress: bool
) -> list[str]:
    from tqdm import tqdm

    failures: list[str] = []
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=spec.name, unit="run", disable=not progress)
    executor = ThreadPoolExecutor(max_workers=max(1, jobs))
    try:
        futures = [executor.submit(pool.execute, r) for r in todo]
        for future in as_completed(futures):
            error = future.result()
            if error:
                failures.append(error)
                bar.write(f"failed: {error}")
            bar.update(1)
    except KeyboardInterrupt:
        # stop queued runs and the ones in flight; what finished stays, the rest is redone on resume
        executor.shutdown(wait=False, cancel_futures=True)
        pool.interrupt()
        executor.shutdown(wait=True)
        bar.close()
        raise interruption(runs, pool.out) from None
    executor.shutdown(wait=True)
    bar.close()
    return failures
