"""A Dask cluster of local processes on 127.0.0.1: ``dask scheduler`` and ``dask worker`` × N, as a
user would start them on other machines (for the tests, ``bench/campaign_throughput.py``, and
trying ``zenfdi campaign --scheduler`` on one machine).

Everything it creates stays in its folder: logs, the scheduler file, the scheduler's and the
workers' scratch space (``DASK_TEMPORARY_DIRECTORY``, ``--local-directory``). Every port is a free
one on 127.0.0.1 (the HTTP servers included, which ``--no-dashboard`` alone leaves on 0.0.0.0:8787).
The processes die with their parent (parent-death signal), and also by themselves: the scheduler
after ``idle_timeout_s`` without work, the workers 15 s after losing the scheduler. :meth:`stop`
ends them by PID, workers first (a worker whose scheduler is gone takes seconds to close).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType

import psutil

from zenfdi.errors import RunError
from zenfdi.orchestrator.campaign.worker_task import RUN_RESOURCE
from zenfdi.processes.linux import set_parent_death_signal

START_TIMEOUT_S = 60.0  # for the scheduler file and the workers to register (a loaded 2-core machine: ~6 s)
STOP_TIMEOUT_S = 15.0  # per process, after SIGTERM, before SIGKILL
WORKER_DEATH_TIMEOUT_S = 15  # a worker exits this long after losing its scheduler


class LoopbackCluster:
    """``workers`` Dask workers (``runs_per_worker`` runs at once each) and their scheduler, in ``folder``."""

    def __init__(
        self,
        folder: Path,
        workers: int = 2,
        runs_per_worker: int = 1,
        env: dict[str, str] | None = None,
        idle_timeout_s: float = 600.0,
    ) -> None:
        self.folder, self.count, self.runs_per_worker = folder, workers, runs_per_worker
        self.idle_timeout_s = idle_timeout_s
        self.env = {
            **os.environ,
            "DASK_TEMPORARY_DIRECTORY": str(folder),
            "DASK_LOGGING__DISTRIBUTED": "warning",
            **(env or {}),
        }
        self.scheduler: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []
        self.address = ""
        self._known: dict[int, psutil.Process] = {}

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        with (self.folder / f"{name}.log").open("wb") as log:
            process = subprocess.Popen(
                [sys.executable, "-m", *argv],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=self.env,
                start_new_session=True,  # a Ctrl-C in the terminal reaches the campaign, not the cluster
                preexec_fn=set_parent_death_signal,  # noqa: PLW1509 - prctl only: async-signal-safe
            )
        self._remember(process.pid)
        return process

    def _remember(self, pid: int) -> None:
        with contextlib.suppress(psutil.Error):
            process = psutil.Process(pid)
            self._known.setdefault(pid, process)
            for child in process.children(recursive=True):
                self._known.setdefault(child.pid, child)

    def start(self) -> LoopbackCluster:
        from distributed import Client

        self.folder.mkdir(parents=True, exist_ok=True)
        scheduler_file = self.folder / "scheduler.json"
        self.scheduler = self._spawn(
            "scheduler",
            [
                "distributed.cli.dask_scheduler",
                *("--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(scheduler_file)),
                *("--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--idle-timeout", f"{self.idle_timeout_s}s"),
            ],
        )
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            if self.scheduler.poll() is not None or time.monotonic() > deadline:
                raise RunError(f"dask scheduler did not start; see {self.folder / 'scheduler.log'}")
            time.sleep(0.05)
        self.address = json.loads(scheduler_file.read_text())["address"]
        for index in range(self.count):
            name = f"w{index}"
            self.workers.append(
                self._spawn(
                    name,
                    [
                        "distributed.cli.dask_worker",
                        self.address,
                        *("--name", name, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1"),
                        *("--resources", f"{RUN_RESOURCE}={self.runs_per_worker}"),
                        *("--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--memory-limit", "0"),
                        *("--local-directory", str(self.folder / name)),
                        *("--death-timeout", str(WORKER_DEATH_TIMEOUT_S)),
                    ],
                )
            )
        with Client(self.address, timeout=START_TIMEOUT_S, set_as_default=False) as client:
            client.wait_for_workers(self.count, timeout=START_TIMEOUT_S)
        for process in [self.scheduler, *self.workers]:
            self._remember(process.pid)
        return self

    def pids(self) -> list[int]:
        """Every process of the cluster seen so far (and those now under it: runs' supervisors and theirs)."""
        for process in [self.scheduler, *self.workers]:
            if process is not None:
                self._remember(process.pid)
        return list(self._known)

    def stop(self) -> list[int]:
        """End every process by PID, workers first; the PIDs that had to be killed (a tidy stop gives [])."""
        self.pids()
        for group in (self.workers, [self.scheduler] if self.scheduler else []):
            for process in group:
                if process.poll() is None:
                    process.send_signal(signal.SIGTERM)
            for process in group:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=STOP_TIMEOUT_S)
        _, alive = psutil.wait_procs(list(self._known.values()), timeout=STOP_TIMEOUT_S)
        for left in alive:
            with contextlib.suppress(psutil.Error):
                left.kill()
        for child in self.workers + ([self.scheduler] if self.scheduler else []):
            child.wait()  # reaped, killed or not
        return [p.pid for p in alive]

    def __enter__(self) -> LoopbackCluster:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.stop()
