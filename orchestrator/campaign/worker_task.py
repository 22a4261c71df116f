"""What a Dask worker does for one campaign run (:func:`run_on_worker`) and what it sends back.

The run is the same ``python -m zenfdi simulate|run INPUT --out OUT --no-figures`` as a local
campaign's, started through :mod:`zenfdi.processes.supervise` so that its processes end with the
worker, in a scratch folder of its own under the worker's ``--local-directory`` (removed when the
task ends; a killed worker's leftovers are purged by the next worker started there). It sends back
the files of the run folder; the client writes them.

Failures come back as data (:class:`RunOutcome` with an ``error``), never as an exception: a run
that fails is not retried by Dask, and an exception class the client cannot import would arrive as
pickle bytes. The scheduler unpickles the task too, so this module imports only the standard library
and :mod:`zenfdi` at module level.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from zenfdi import __version__
from zenfdi.orchestrator.foxglove.view import MCAP_NAME

RUN_RESOURCE = "runs"  # worker resource: a worker started with --resources runs=K runs K at once
CALIBRATION_NAME = "calibration.json"  # the run's calibration file, next to its input in the scratch folder
POLL_S = 0.5  # how often a running task checks for a stop or its timeout
OUTPUT_TAIL_BYTES = 4096  # of the run's stderr/stdout kept for its error line


@dataclass(frozen=True)
class RunJob:
    """One run as the worker needs it: nothing in it refers to the client's files."""

    label: str  # "<point> seed <s>", for logs and the scratch folder's name
    command: str  # "simulate" (lockstep) or "run" (emulator)
    scenario_yaml: str  # the run's input; a calibration file is named CALIBRATION_NAME
    calibration: bytes | None  # that file's content
    traces: bool  # send traces/ back
    timeout_s: float  # wall s after which the run is stopped and failed
    version: str  # zenfdi version of the client


@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back of one run: its folder's files, or why it failed."""

    files: dict[str, bytes] | None  # the run folder (relative POSIX path -> content) when it finished
    error: str | None  # why not, one line
    worker: str = ""
    seconds: float = 0.0  # wall time on the worker


def run_on_worker(job: RunJob, stop_event: str) -> RunOutcome:
    """The Dask task: run ``job`` (supervised) and return its files, or why not.

    It stops early, with the error ``"stopped"`` that no client reads, when the campaign's
    ``distributed.Event`` named ``stop_event`` is set (Ctrl-C on the client) or when the worker
    no longer holds the task (cancelled, or its client went away).
    """
    from distributed import Event, get_worker

    worker = get_worker()
    key = worker.get_current_task()
    stop = Event(stop_event)

    def stop_requested() -> bool:
        task = worker.state.tasks.get(key)
        return task is None or task.state in ("cancelled", "released") or stop.is_set()

    started = time.monotonic()
    name = str(worker.name)
    if job.version != __version__:
        return RunOutcome(None, f"the worker has zenfdi {__version__} but the client {job.version}", name)
    scratch = Path(tempfile.mkdtemp(prefix=f"{job.label.replace(' ', '-')}-", dir=worker.local_directory))
    try:
        error = run_supervised(job, scratch, stop_requested)
        files = None if error else result_files(scratch / "out", job.traces)
        return RunOutcome(files, error, name, round(time.monotonic() - started, 3))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_supervised(job: RunJob, scratch: Path, stop_requested: Callable[[], bool]) -> str | None:
    """Run ``job`` in ``scratch`` (results in ``scratch/out``); an error line, or None when it finished."""
    source = scratch / "input.yaml"
    source.write_text(job.scenario_yaml)
    if job.calibration is not None:
        (scratch / CALIBRATION_NAME).write_bytes(job.calibration)
    out = scratch / "out"
    command = [sys.executable, "-m", "zenfdi", job.command, str(source), "--out", str(out), "--no-figures"]
    supervised = [sys.executable, "-m", "zenfdi.processes.supervise", "--parent", str(os.getpid()), "--", *command]
    stdout, stderr = scratch / "stdout.txt", scratch / "stderr.txt"
    deadline = time.monotonic() + job.timeout_s
    with stdout.open("wb") as out_file, stderr.open("wb") as err_file:
        # the supervisor's stdin is a pipe from this worker: it ends the run when the pipe closes
        process = subprocess.Popen(supervised, cwd=scratch, stdin=subprocess.PIPE, stdout=out_file, stderr=err_file)
    try:
        while True:
            try:
                code = process.wait(timeout=POLL_S)
                break
            except subprocess.TimeoutExpired:
                pass
            if stop_requested():
                return "stopped"
            if time.monotonic() > deadline:
                return f"did not finish within {job.timeout_s:.0f} s"
    finally:
        if process.poll() is None:
            process.terminate()  # the supervisor ends the run's processes, then exits
            process.wait()
        if process.stdin is not None:
            process.stdin.close()
    if code != 0 or not (out / "summary.json").exists():
        lines = (tail(stderr) or tail(stdout)).strip().splitlines()
        return f"exit {code}: {lines[-1] if lines else 'no output'}"
    return None


def tail(path: Path) -> str:
    with path.open("rb") as handle:
        handle.seek(max(0, path.stat().st_size - OUTPUT_TAIL_BYTES))
        return handle.read().decode(errors="replace")


def result_files(folder: Path, traces: bool) -> dict[str, bytes]:
    """Every file of the run folder but ``scenario.yaml`` (the client writes its own: this one names the
    worker's scratch copy of a calibration file), and but ``traces/`` and ``run.mcap`` (a recording of
    the same, for Foxglove) unless ``traces``."""
    files = {}
    for path in sorted(folder.rglob("*")):
        name = path.relative_to(folder).as_posix()
        recording = name.startswith("traces/") or name == MCAP_NAME
        if path.is_file() and name != "scenario.yaml" and (traces or not recording):
            files[name] = path.read_bytes()
    return files
