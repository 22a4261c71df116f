"""Helpers for integration tests: run ``zenfdi`` processes, wait on their output, leave nothing behind."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent


def pid_alive(pid: int) -> bool:
    """True while the process exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def wait_until(condition, timeout: float, interval: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return condition()


def run_args(
    scenario: str | Path,
    out: Path,
    *,
    run_id: str | None = None,
    listen: str | None = None,
    no_acl: bool = False,
    figures: bool = False,
    sets: Sequence[str] = (),
) -> list[str]:
    """The ``zenfdi run`` arguments of a live test: ``scenario`` into ``out``, no figures unless
    ``figures``, on run id ``run_id`` listening on ``listen`` if given, ``--no-acl``, ``--set`` each of ``sets``."""
    args = ["run", str(scenario), "--out", str(out), *([] if figures else ["--no-figures"])]
    args += [*(["--run-id", run_id] if run_id else []), *(["--listen", listen] if listen else [])]
    return [*args, *(["--no-acl"] if no_acl else []), *(arg for setting in sets for arg in ("--set", setting))]


class Zenfdi:
    """One ``python -m zenfdi ...`` process whose output lines can be waited for; ``prefix`` runs it
    through another command (``ip netns exec NS``, which execs: the PID is still zenfdi's)."""

    def __init__(self, *args: str, registry: list[int] | None = None, prefix: list[str] | None = None) -> None:
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.process = subprocess.Popen(
            [*(prefix or []), sys.executable, "-m", "zenfdi", *args],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.registry = registry if registry is not None else []
        self.registry.append(self.process.pid)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def expect(self, pattern: str, timeout: float) -> re.Match:
        """Block until an output line matches ``pattern``; fail with the output so far."""
        regex = re.compile(pattern)
        for line in self.lines:
            if match := regex.search(line):
                return match
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
            if match := regex.search(line):
                return match
        raise AssertionError(
            f"no line matching {pattern!r} within {timeout} s; output:\n" + "\n".join(self.lines[-40:])
        )

    def child_pids(self) -> dict[str, int]:
        match = self.expect(r"orchestrator \| spawned (.*)", 30)
        pids = {name: int(pid) for name, pid in (item.split("=") for item in match.group(1).split())}
        self.registry.extend(pids.values())
        return pids

    def wait(self, timeout: float) -> int:
        code = self.process.wait(timeout=timeout)
        self.expect_end()
        return code

    def expect_end(self) -> None:
        while True:
            try:
                line = self._queue.get(timeout=2)
            except queue.Empty:
                return
            if line is None:
                return
            self.lines.append(line)

    def signal(self, sig: int) -> None:
        os.kill(self.process.pid, sig)


class RunProbe:
    """A Zenoh client of a live run that waits for events: a telemetry batch reaching a run time."""

    def __init__(self, endpoint: str, run_id: str, count: int = 5) -> None:
        from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
        from zenfdi.wire.keys import Keys

        self.bus = ZenohBus.open(zenoh_config("client", connect=[endpoint]), wait=30.0)
        self.keys = Keys(run_id)
        self._telemetry = self.bus.subscribe(self.keys.telemetries, depth=1024)
        self.reached = 0.0
        self.count = count

    def wait_run_time(self, t: float, timeout: float = 60.0) -> float:
        """Block until some agent has published telemetry of run time >= ``t`` s; returns that time."""
        from zenfdi.wire import messages as msg

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for _key, payload, _ in self._telemetry.drain():
                batch = msg.decode(msg.AgentTelemetry, payload, msg.Expect.any_robot(self.count))
                self.reached = max(self.reached, float(batch.time[-1]))
            if self.reached >= t:
                return self.reached
            time.sleep(0.01)
        raise AssertionError(f"no telemetry of run time >= {t} s within {timeout} s (reached {self.reached})")

    def close(self) -> None:
        self.bus.close()

    def __enter__(self) -> RunProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def reap(pids: list[int]) -> list[int]:
    """Kill what is still alive (by PID) and return those PIDs: a tidy test returns []."""
    left = [pid for pid in pids if pid_alive(pid)]
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return left
