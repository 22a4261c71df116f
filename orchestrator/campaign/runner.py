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
import itertools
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
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError

from zenfdi.errors import ScenarioError, ZenfdiError
from zenfdi.orchestrator.campaign.forks import LockstepForks
from zenfdi.orchestrator.run.preflight import preflight
from zenfdi.processes.forkserver import Forked
from zenfdi.scenario import Scenario, Strict, read_yaml, scenario_from_dict, set_dotted
from zenfdi.validation import describe_validation_error

log = logging.getLogger(__name__)


class CampaignInterrupted(ZenfdiError):  # noqa: N818 - an interruption the user asked for, not an error
    """Ctrl-C during a campaign: finished runs are kept."""


class CampaignSpec(Strict):
    name: str
    base: str  # scenario file, relative to the campaign file
    runner: Literal["emulator", "lockstep"] = "lockstep"
    seeds: list[int] = Field(default=[0], min_length=1)
    sweep: dict[str, list[Any]] = {}  # dotted scenario field -> values; the grid is their product
    variants: dict[str, dict[str, Any]] = {}  # name -> dotted overrides: one more axis of the grid, "variant"
    set: dict[str, Any] = {}  # fixed overrides of the base scenario
    margins: list[float] = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]  # threshold multipliers for the margin sweep


@dataclass(frozen=True)
class Run:
    point: int
    params: dict[str, Any]
    seed: int
    scenario: Scenario

    @property
    def name(self) -> str:
        label = "_".join(f"{key.rsplit('.', 1)[-1]}={value}" for key, value in self.params.items())
        safe = "".join(c if c.isalnum() or c in "=._-" else "-" for c in label)[:80]
        return f"p{self.point:02d}" + (f"-{safe}" if safe else "")


@dataclass(frozen=True)
class CampaignResult:
    runs: int  # in the grid
    ran: int  # run by this invocation
    failures: list[str]
    rows: int  # in campaign.csv


def load_campaign(path: Path, runner: str | None = None) -> tuple[CampaignSpec, list[Run]]:
    """Read the campaign and build (and validate) every run before anything runs, for ``runner``
    (default: the campaign's own), with the checks of a real start (:func:`preflight`)."""
    if runner not in (None, "emulator", "lockstep"):
        raise ScenarioError(f"runner: expected emulator or lockstep but found {runner!r}")
    data = read_yaml(path)
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"campaign {describe_validation_error(exc)}") from None
    base_path = (path.parent / spec.base).resolve()
    base = read_yaml(base_path)
    for dotted, value in spec.set.items():
        base = set_dotted(base, dotted, value)
    for dotted, values in spec.sweep.items():
        if not values:
            raise ScenarioError(f"sweep.{dotted}: expected a non-empty list of values but found []")
    axes = {**({"variant": list(spec.variants)} if spec.variants else {}), **spec.sweep}
    fields = list(axes)
    runs: list[Run] = []
    for point, combination in enumerate(itertools.product(*(axes[f] for f in fields))):
        params = dict(zip(fields, combination, strict=True))
        data_point = base
        for dotted, value in params.items():
            overrides = spec.variants[value].items() if dotted == "variant" else [(dotted, value)]
            for field, setting in overrides:
                data_point = set_dotted(data_point, field, setting)
        for seed in spec.seeds:
            try:
                scenario = scenario_from_dict(set_dotted(data_point, "seed", seed), base_dir=base_path.parent)
                preflight(scenario, "emulator" if (runner or spec.runner) == "emulator" else "lockstep")
            except ZenfdiError as exc:
                where = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "the base scenario"
                raise ScenarioError(f"sweep ({where}): {exc}") from None
            runs.append(Run(point=point, params=params, seed=seed, scenario=scenario))
    return spec, runs


def run_dir(out: Path, run: Run) -> Path:
    return out / "runs" / run.name / f"seed-{run.seed}"


def temporary_run_dir(out: Path, run: Run) -> Path:
    """Where a run is written until it is complete, then renamed to :func:`run_dir`."""
    return out / "runs" / run.name / f".tmp-seed-{run.seed}"


def interruption(runs: list[Run], out: Path) -> CampaignInterrupted:
    done = sum((run_dir(out, r) / "summary.json").exists() for r in runs)
    return CampaignInterrupted(
        f"interrupted: {done} of {len(runs)} runs are finished and kept; rerun the same command to resume"
    )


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
        source.write_text(yaml.safe_dump(run.scenario.model_dump(mode="json"), sort_keys=False))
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
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.yaml").write_text(yaml.safe_dump({**spec.model_dump(), "runner": runner}, sort_keys=False))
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
