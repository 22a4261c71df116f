"""Who starts the plant and the agents of an emulator run: the :class:`Launcher` interface, child
processes docker-compose style (:class:`ProcessLauncher`: prefixed output, tidy teardown), the same
forked from a pre-imported launcher process (:class:`ForkLauncher`, the default on Linux), and
:class:`NoLauncher` for processes started elsewhere (``--launch none``).

:class:`ProcessLauncher` starts each child with ``subprocess`` (never fork after a Zenoh session is
open), so every child pays the interpreter's start and imports (≈ 0.5-1 s of CPU). :class:`ForkLauncher`
starts the fork server (``zenfdi/processes/forkserver.py``) that has imported the roles once and forks each child
on request; each child opens its own Zenoh session after the fork. On Linux the children get SIGTERM
if the orchestrator dies (a parent-death signal: orchestrator -> child, or orchestrator -> launcher ->
child); they also watch the orchestrator's liveliness token, which covers processes on other hosts.
With access control on, each child gets its own ``user:password`` in its environment
(``ZENFDI_CREDENTIALS``) — handed over the launcher's private socket for a forked child — never on its
command line, which ``ps`` shows to every user.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO, Any, Protocol

from zenfdi.access import PLANT, ROS2, robot_user
from zenfdi.bus.connection import Login
from zenfdi.deployment import child_environment
from zenfdi.errors import RunError
from zenfdi.processes.forkserver import ForkServer
from zenfdi.processes.linux import LINUX, set_parent_death_signal

CLI_ENTRY = "zenfdi.cli:main"  # what a forked child of the run runs: ``zenfdi ARGV``
PRELOAD = ("zenfdi.agents.process", "zenfdi.bus.zenoh_bus", "zenfdi.cli", "zenfdi.plant.process")  # every child's


@dataclass(frozen=True)
class Exited:
    """A launched process that has ended: its name, exit code and last line of output."""

    name: str
    code: int | None
    last_line: str


class Launcher(Protocol):
    """Who starts the plant and the agents of a run, and stops them."""

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        """Start the plant and one agent per robot for run ``run_id``; their names and PIDs."""
        ...

    def exited(self) -> list[Exited]: ...

    def stop_all(self, grace: float, step: float = 1.2) -> dict[str, str]:
        """End every launched process (after ``grace`` s to end by itself, then signals ``step`` s
        apart); how each ended."""
        ...


class NoLauncher:
    """``--launch none``: the processes are started elsewhere (by hand, compose, other hosts)."""

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        return {}

    def exited(self) -> list[Exited]:
        return []

    def stop_all(self, grace: float, step: float = 1.2) -> dict[str, str]:
        return {}


class Handle(Protocol):
    """What the launchers need of a child process (``subprocess.Popen`` has it)."""

    @property
    def pid(self) -> int: ...

    @property
    def returncode(self) -> int | Any: ...

    def poll(self) -> int | None: ...

    def send_signal(self, sig: int) -> None: ...

    def wait(self, timeout: float | None = None) -> int: ...


@dataclass
class Child:
    """A launched process: its name, handle, output and last lines."""

    name: str
    process: Handle
    output: IO[str] | None = None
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
        self.adapter = "none"  # the ROS 2 adapter: "none", "out" (beside the plant), "plant" (in its place)
        self.prepare()

    def prepare(self) -> None:
        """What a launcher does once built, before its first launch (nothing here)."""

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        children = [self.spawn(name, argv, login) for name, argv, login in self.commands(run_id, robots)]
        return {child.name: child.pid for child in children}

    def commands(self, run_id: str, robots: int) -> list[tuple[str, list[str], Login | None]]:
        """Each child of the run: its name, ``zenfdi`` arguments and login."""
        connect = [arg for endpoint in self.endpoints for arg in ("--connect", endpoint)]
        common = ["--run", run_id, *connect, "--wait", str(self.wait), *self.extra_args]
        out: list[tuple[str, list[str], Login | None]] = []
        if self.adapter != "plant":
            out.append(("plant", ["plant", *common], self.logins.get(PLANT)))
        if self.adapter != "none":
            out.append(("ros2", ["ros2", *common], self.logins.get(ROS2)))
        for robot in range(1, robots + 1):
            argv = ["agent", "--robot", str(robot), *common]
            out.append((f"agent-{robot}", argv, self.logins.get(robot_user(robot))))
        return out

    def spawn(self, name: str, argv: list[str], login: Login | None = None) -> Child:
        """Start ``zenfdi ARGV`` as child ``name``."""
        env = {**child_environment(os.environ, login), "PYTHONUNBUFFERED": "1"}
        process = subprocess.Popen(
            [sys.executable, "-m", "zenfdi", *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            # runs between fork and exec, where only async-signal-safe calls belong: prctl is one
            preexec_fn=set_parent_death_signal if LINUX else None,  # noqa: PLW1509
            text=True,
            errors="replace",
        )
        return self.adopt(Child(name=name, process=process, output=process.stdout))

    def adopt(self, child: Child) -> Child:
        """Relay ``child``'s output and count it among the children to stop."""
        self.width = max(self.width, len(child.name))
        child.reader = threading.Thread(target=self._pump, args=(child,), daemon=True, name=f"out-{child.name}")
        child.reader.start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        if child.output is None:
            return
        with child.output:
            for raw in child.output:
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


def forking_supported() -> bool:
    """The fork launcher needs Linux (parent-death signals, pidfds)."""
    return sys.platform.startswith("linux") and hasattr(os, "pidfd_open") and hasattr(socket, "send_fds")


class ForkLauncher(ProcessLauncher):
    """:class:`ProcessLauncher`'s children forked from the fork server (``zenfdi/processes/forkserver.py``)
    that has imported them, started here at once so that its imports overlap the orchestrator's own
    start. The server ends with the orchestrator (its socket closes, or its parent-death signal)."""

    def prepare(self) -> None:
        """Start the fork server at once: its imports overlap the orchestrator's own start."""
        env = {**child_environment(os.environ, None), "PYTHONUNBUFFERED": "1"}
        env.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported: one BLAS thread per child
        self.forks = ForkServer(CLI_ENTRY, PRELOAD, env)
        self.server = self.forks.process
        self.server_output = Child(name="launcher", process=self.server, output=self.server.stdout)
        self.server_output.reader = threading.Thread(target=self._pump, args=(self.server_output,), daemon=True)
        self.server_output.reader.start()

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        """The children's names and PIDs, and the launcher's (``launcher``), which is a process of the run
        too. Every request is sent before the first answer is awaited: the launcher forks back to back."""
        pending = deque((name, self._request(name, argv, login)) for name, argv, login in self.commands(run_id, robots))
        children = []
        try:
            while pending:
                name, output = pending.popleft()
                children.append(self._adopt_forked(name, output))
        except RunError:
            for _, output in pending:
                os.close(output)
            raise
        return {"launcher": self.server.pid, **{child.name: child.pid for child in children}}

    def spawn(self, name: str, argv: list[str], login: Login | None = None) -> Child:
        """Have the launcher fork ``zenfdi ARGV`` as child ``name``, its output on a new pipe."""
        return self._adopt_forked(name, self._request(name, argv, login))

    def _request(self, name: str, argv: list[str], login: Login | None) -> int:
        """Ask the launcher for child ``name``; the read end of its output pipe."""
        read_end, write_end = os.pipe()
        try:
            self.forks.request(name, argv, login.line() if login else None, write_end)
        except RunError:
            os.close(read_end)
            raise
        return read_end

    def _adopt_forked(self, name: str, read_end: int) -> Child:
        """Child ``name`` from the launcher's answer to the oldest request still unanswered, its own."""
        reply = self.forks.started(self.wait)
        if not reply or "pid" not in reply:
            os.close(read_end)
            if reply is None:
                raise RunError(f"expected the launcher to fork {name} within {self.wait:.0f} s but it did not")
            said = reply.get("error") if reply else f"it ended: {self._last_words()}"
            raise RunError(f"expected the launcher to fork {name} but {said}")
        output = open(read_end, encoding="utf-8", errors="replace")  # noqa: SIM115 - closed by its reader
        return self.adopt(Child(name=name, process=self.forks.child(reply["pid"]), output=output))

    def _last_words(self) -> str:
        return self.server_output.tail[-1] if self.server_output.tail else f"code {self.server.poll()}"

    def stop_all(self, grace: float = 2.0, step: float = 1.2) -> dict[str, str]:
        how = super().stop_all(grace, step)
        self.forks.close()  # the launcher's end of input: it exits
        if self.server_output.reader is not None:
            self.server_output.reader.join(timeout=1.0)
        return how
