"""Child processes of an emulator run, docker-compose style: prefixed output, tidy teardown.

Children are started with ``subprocess`` (never fork after a Zenoh session is open) and, on Linux,
with a parent-death signal so that they get SIGTERM if the orchestrator dies; they also watch the
orchestrator's liveliness token, which covers processes on other hosts.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec: no Python-level state used
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    tail: deque = field(default_factory=lambda: deque(maxlen=20))  # last output lines, for error messages
    _reader: threading.Thread | None = None

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None


class Children:
    def __init__(self, echo: bool = True) -> None:
        self.children: list[Child] = []
        self.echo = echo
        self._print_lock = threading.Lock()
        self.width = 0

    def spawn(self, name: str, argv: list[str]) -> Child:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        process = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            text=True,
            errors="replace",
        )
        child = Child(name=name, process=process)
        self.width = max(self.width, len(name))
        child._reader = threading.Thread(target=self._pump, args=(child,), daemon=True, name=f"out-{name}")
        child._reader.start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        assert child.process.stdout is not None
        for line in child.process.stdout:
            line = line.rstrip("\n")
            child.tail.append(line)
            if self.echo:
                with self._print_lock:
                    print(f"{child.name:<{self.width}} | {line}", flush=True)

    def exited(self) -> list[Child]:
        return [c for c in self.children if not c.alive()]

    def stop_all(self, grace: float = 2.0, step: float = 1.2) -> dict[str, str]:
        """Wait ``grace`` s for children to exit by themselves, then SIGINT, SIGTERM, SIGKILL, ``step`` s apart.

        Returns how each child ended. Total at most grace + 3 * step s.
        """
        how: dict[str, str] = {}
        deadline = time.monotonic() + grace
        for sig, label in ((None, "exited"), (signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM"), (signal.SIGKILL, "SIGKILL")):
            for child in self.children:
                if child.alive() and sig is not None:
                    try:
                        child.process.send_signal(sig)
                    except ProcessLookupError:
                        pass
            while time.monotonic() < deadline and any(c.alive() for c in self.children):
                time.sleep(0.02)
            for child in self.children:
                if child.name not in how and not child.alive():
                    how[child.name] = label if sig is not None else f"exited ({child.process.returncode})"
            if all(not c.alive() for c in self.children):
                break
            deadline = time.monotonic() + step
        for child in self.children:
            try:
                child.process.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                how[child.name] = "did not exit"
            if child._reader is not None:
                child._reader.join(timeout=1.0)
        return how
