"""Who starts the plant and the agents of an emulator run: the :class:`Launcher` interface, child
processes docker-compose style (:class:`ProcessLauncher`: prefixed output, tidy teardown), and
:class:`NoLauncher` for processes started elsewhere (``--launch none``).

Children are started with ``subprocess`` (never fork after a Zenoh session is open) and, on Linux,
with a parent-death signal so that they get SIGTERM if the orchestrator dies; they also watch the
orchestrator's liveliness token, which covers processes on other hosts. With access control on,
each child gets its own ``user:password`` in its environment (``ZENFDI_CREDENTIALS``), never on
its command line, which ``ps`` shows to every user.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from zenfdi.access import PLANT, Login, robot_user
from zenfdi.deployment import child_environment

PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class Exited:
    """A launched process that has ended: its name, exit code and last line of output."""

    name: str
    code: int | None
    last_line: str


class Launcher(Protocol):
    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        """Start the plant and one agent per robot for run ``run_id``; their names and PIDs."""
        ...

    def exited(self) -> list[Exited]: ...

    def stop_all(self, grace: float) -> dict[str, str]:
        """End every launched process (after ``grace`` s to end by itself); how each ended."""
        ...


class NoLauncher:
    """``--launch none``: the processes are started elsewhere (by hand, compose, other hosts)."""

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        return {}

    def exited(self) -> list[Exited]:
        return []

    def stop_all(self, grace: float) -> dict[str, str]:
        return {}


def _die_with_parent() -> None:  # runs in the child between fork and exec: no Python-level state used
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    name: str
    process: subprocess.Popen[str]
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=20))  # last output lines, for error messages
    reader: threading.Thread | None = None

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None


class ProcessLauncher:
    """The plant and agents as ``python -m zenfdi plant|agent`` children connecting to ``endpoints``;
    ``logins``: each child's credentials by user name (none: the router does not ask)."""

    def __init__(
        self,
        endpoints: list[str],
        wait: float,
        echo: bool = True,
        extra_args: tuple[str, ...] = (),
        logins: Mapping[str, Login] | None = None,
    ) -> None:
        self.endpoints, self.wait, self.echo, self.extra_args = endpoints, wait, echo, extra_args
        self.logins: Mapping[str, Login] = logins or {}
        self.children: list[Child] = []
        self._print_lock = threading.Lock()
        self.width = 0

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        base = [sys.executable, "-m", "zenfdi"]
        connect = [arg for endpoint in self.endpoints for arg in ("--connect", endpoint)]
        common = ["--run", run_id, *connect, "--wait", str(self.wait), *self.extra_args]
        children = [self.spawn("plant", [*base, "plant", *common], self.logins.get(PLANT))]
        for robot in range(1, robots + 1):
            argv = [*base, "agent", "--robot", str(robot), *common]
            children.append(self.spawn(f"agent-{robot}", argv, self.logins.get(robot_user(robot))))
        return {child.name: child.pid for child in children}

    def spawn(self, name: str, argv: list[str], login: Login | None = None) -> Child:
        env = {**child_environment(os.environ, login), "PYTHONUNBUFFERED": "1"}
        process = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            # runs between fork and exec, where only async-signal-safe calls belong: prctl is one
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,  # noqa: PLW1509
            text=True,
            errors="replace",
        )
        child = Child(name=name, process=process)
        self.width = max(self.width, len(name))
        child.reader = threading.Thread(target=self._pump, args=(child,), daemon=True, name=f"out-{name}")
        child.reader.start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        if child.process.stdout is None:
            return
        for raw in child.process.stdout:
            line = raw.rstrip("\n")
            child.tail.append(line)
            if self.echo:
                with self._print_lock:
                    print(f"{child.name:<{self.width}} | {line}", flush=True)

    def exited(self) -> list[Exited]:
        return [
            Exited(c.name, c.process.returncode, c.tail[-1] if c.tail else "(no output)")
            for c in self.children
            if not c.alive()
        ]

    def stop_all(self, grace: float = 2.0, step: float = 1.2) -> dict[str, str]:
        """Wait ``grace`` s for children to exit by themselves, then SIGINT, SIGTERM, SIGKILL, ``step`` s apart.

        Returns how each child ended. Total at most grace + 3 * step s.
        """
        how: dict[str, str] = {}
        deadline = time.monotonic() + grace
        signals = (
            (None, "exited"),
            (signal.SIGINT, "SIGINT"),
            (signal.SIGTERM, "SIGTERM"),
            (signal.SIGKILL, "SIGKILL"),
        )
        for sig, label in signals:
            for child in self.children:
                if child.alive() and sig is not None:
                    with contextlib.suppress(ProcessLookupError):
                        child.process.send_signal(sig)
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
            if child.reader is not None:
                child.reader.join(timeout=1.0)
        return how
