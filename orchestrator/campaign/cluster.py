"""Campaign runs on a Dask cluster: ``zenfdi campaign CAMPAIGN --out DIR --scheduler tcp://HOST:PORT``.

Every run is a task (:func:`zenfdi.orchestrator.campaign.worker_task.run_on_worker`) that takes one unit of
the workers' ``runs`` resource, so a worker started with ``--resources runs=1`` runs one at a time
(a 50-robot emulator run needs the worker's cores to itself). The worker runs it in a scratch
folder of its own and sends the run folder's files back; this client writes them into
``DIR/runs/<point>/seed-<s>`` through the same temporary folder and rename as a local run, so the
layout, resume, the table and the report are those of a local campaign.

- A run that fails (exits non-zero, times out, raises, or whose worker is lost for good) is
  submitted once more under a fresh key, then recorded as failed with its error. Before that, the
  scheduler itself moves the task of a lost worker to another one, up to its own
  ``distributed.scheduler.allowed-failures`` (3 by default), unseen by this client.
- Ctrl-C (or SIGTERM): queued runs are cancelled, running ones stop within a second (their task
  watches a campaign ``distributed.Event`` and its own state), finished ones stay.
- Keys are unique per invocation: a key reused right after a cancel comes back cancelled.

``distributed`` is imported only here, and only when a scheduler is given.
"""

from __future__ import annotations

import logging
import shutil
import uuid
from pathlib import Path, PurePosixPath
from types import ModuleType
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import yaml

from zenfdi import __version__
from zenfdi.errors import RunError
from zenfdi.orchestrator.campaign.spec import CampaignSpec, Run, interruption, run_dir, temporary_run_dir
from zenfdi.orchestrator.campaign.worker_task import CALIBRATION_NAME, RUN_RESOURCE, RunJob, RunOutcome, run_on_worker
from zenfdi.scenario import scenario_to_yaml
from zenfdi.scenario.io import run_input

if TYPE_CHECKING:
    from distributed import Client, Future

log = logging.getLogger(__name__)

SCHEMES = ("tcp", "tls")
CONNECT_TIMEOUT_S = 20.0
ATTEMPTS = 2  # a failed run is tried once more
RUN_TIMEOUT_BASE_S = 300.0  # wall s allowed to any run (start-up of a 50-robot emulator run: about 30 s) ...
RUN_TIMEOUT_PER_SCENARIO_S = 5.0  # ... plus this many wall s per s of scenario time (the emulator runs in real time)


def import_distributed() -> ModuleType:
    try:
        import distributed
    except ModuleNotFoundError:  # an optional dependency
        missing = "--scheduler: expected dask distributed (pip install 'zenfdi[cluster]') but found none"
        raise RunError(missing) from None
    return distributed


def check_address(address: str) -> None:
    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in SCHEMES or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise RunError(f"--scheduler: expected a scheduler address tcp://HOST:PORT but found {address!r}")


def connect(address: str) -> Client:
    distributed = import_distributed()
    check_address(address)
    try:
        return distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except OSError as exc:
        raise RunError(f"--scheduler: expected a Dask scheduler at {address} but {exc}") from None


def check_workers(client: Client, address: str) -> None:
    """Refuse a cluster whose workers cannot take a run (they would wait forever); none yet is fine."""
    workers = client.scheduler_info(n_workers=-1)["workers"]
    slots = sum(w.get("resources", {}).get(RUN_RESOURCE, 0) for w in workers.values())
    if workers and not slots:
        raise RunError(
            f'--scheduler: expected workers started with --resources "{RUN_RESOURCE}=1" but none of the '
            f"{len(workers)} workers at {address} has a {RUN_RESOURCE!r} resource"
        )
    log.info("%s: %d workers, %g runs at once", address, len(workers), slots)
    if not workers:
        log.warning('%s has no worker yet: runs wait for one started with --resources "%s=1"', address, RUN_RESOURCE)


def job_for(run: Run, runner: str, traces: bool) -> RunJob:
    """The run as a worker needs it: its scenario, with a calibration file's content rather than its path."""
    data = run_input(run.scenario)
    calibration = run.scenario.calibration_path()
    content = None
    if calibration is not None and calibration.is_file():  # a missing one fails the run as it would locally
        content = calibration.read_bytes()
        data["thresholds"]["calibration"] = CALIBRATION_NAME
    return RunJob(
        label=f"{run.name} seed {run.seed}",
        command="run" if runner == "emulator" else "simulate",
        scenario_yaml=yaml.safe_dump(data, sort_keys=False),
        calibration=content,
        traces=traces,
        timeout_s=RUN_TIMEOUT_BASE_S + RUN_TIMEOUT_PER_SCENARIO_S * run.scenario.duration,
        version=__version__,
    )


def outcome_of(future: Future) -> RunOutcome:
    """What the task sent back, or how it failed: a task error, a lost worker, a cancel by someone else."""
    from distributed import KilledWorker

    if future.status == "finished":
        return future.result()
    if future.status == "cancelled":
        return RunOutcome(None, "cancelled on the scheduler (was it restarted?)")
    exc = future.exception()
    if isinstance(exc, KilledWorker):
        return RunOutcome(None, f"its worker was lost while running it ({exc.last_worker.address})")
    lines = str(exc).strip().splitlines()
    return RunOutcome(None, f"{type(exc).__name__}: {lines[0] if lines else 'no message'}")


def write_run(out: Path, run: Run, files: dict[str, bytes]) -> str | None:
    """The run's files into its folder, atomically as a local run; an error line if they do not fit one."""
    names = [PurePosixPath(name) for name in files]
    if "summary.json" not in files or any(n.is_absolute() or ".." in n.parts for n in names):
        return f"the worker sent files that are not a run folder: {sorted(files)[:5]}"
    temporary = temporary_run_dir(out, run)
    shutil.rmtree(temporary, ignore_errors=True)
    temporary.mkdir(parents=True)
    for name, content in files.items():
        path = temporary / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
    # the scenario as resolved here, as a local run writes it: replayable on this machine
    (temporary / "scenario.yaml").write_text(scenario_to_yaml(run.scenario))
    temporary.replace(run_dir(out, run))
    return None


def run_on_cluster(
    address: str,
    spec: CampaignSpec,
    runs: list[Run],
    todo: list[Run],
    runner: str,
    out: Path,
    traces: bool = True,
    progress: bool = True,
) -> list[str]:
    """Run ``todo`` (of the campaign's ``runs``) on the cluster at ``address``; the failures, one line each."""
    from distributed import Event, as_completed
    from tqdm import tqdm

    jobs = [(run, job_for(run, runner, traces)) for run in todo]
    client = connect(address)
    try:
        check_workers(client, address)
        invocation = f"{spec.name}-{uuid.uuid4().hex[:8]}"
        stop = Event(f"{invocation}-stop", client=client)
        pending: dict[Future, tuple[Run, RunJob, int]] = {}

        def submit(run: Run, job: RunJob, attempt: int) -> Future:
            future = client.submit(
                run_on_worker,
                job,
                stop.name,
                key=f"{invocation}-{run.name}-seed-{run.seed}-attempt-{attempt}",
                resources={RUN_RESOURCE: 1},
                pure=False,
            )
            pending[future] = (run, job, attempt)
            return future

        failures: list[str] = []
        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=spec.name, unit="run", disable=not progress)
        try:
            completed = as_completed([submit(run, job, 1) for run, job in jobs], loop=client.loop)
            for future in completed:
                run, job, attempt = pending.pop(future)
                outcome = outcome_of(future)
                future.release()  # the worker keeps the result's bytes while a future holds them
                error = outcome.error or write_run(out, run, outcome.files or {})
                if error is None:
                    log.debug("%s: %.1f s on %s", job.label, outcome.seconds, outcome.worker)
                elif attempt < ATTEMPTS:
                    log.warning("%s: %s; running it once more", job.label, error)
                    completed.add(submit(run, job, attempt + 1))
                    continue
                else:
                    failures.append(f"{run.name} seed {run.seed}: {error} (after {attempt} attempts)")
                    bar.write(f"failed: {failures[-1]}")
                bar.update(1)
        except KeyboardInterrupt:
            stop.set()
            client.cancel(list(pending))
            bar.close()
            raise interruption(runs, out) from None
        bar.close()
        return failures
    finally:
        client.close()
