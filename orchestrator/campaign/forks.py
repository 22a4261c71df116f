"""Lockstep runs of a campaign forked from one server process that has imported the runner once, so
that each run costs its computation and not the interpreter's start and imports again.

The server (``python -c 'from zenfdi.orchestrator.campaign.forks import serve; serve()'``) reads one JSON
request a line on stdin, forks a child for it and answers ``{"started": pid}``, then
``{"ended": pid, "code": c}`` when the child exits. It ignores Ctrl-C (the campaign interrupts its
runs itself, by PID); at the end of its input it waits for its children and exits. Each child
restores the default Ctrl-C handling, runs one :func:`lockstep_run` and exits with its code.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from zenfdi.errors import ZenfdiError


def lockstep_run(source: str, out: str, output: str) -> int:
    """What ``zenfdi simulate SOURCE --out OUT --no-figures`` does, with every message into ``output``:
    0, 2 (an error, said in one line) or 130 (interrupted)."""
    from zenfdi.orchestrator.lockstep.runner import simulate
    from zenfdi.orchestrator.run.folders import ResultsFolder
    from zenfdi.scenario import load_scenario

    with open(output, "w") as sink:
        os.dup2(sink.fileno(), 1)  # nothing of the run may reach the server's own output: the protocol
        os.dup2(sink.fileno(), 2)
        sys.stdout = sys.stderr = sink
        try:
            scenario = load_scenario(Path(source))
            with ResultsFolder(Path(out), inputs=[Path(source)]) as work:
                simulate(scenario, work, figures=False)
        except ZenfdiError as exc:
            print(f"zenfdi simulate: error: {exc}", file=sink)
            return 2
        except KeyboardInterrupt:
            print("zenfdi simulate: interrupted", file=sink)
            return 130
    return 0


def serve() -> None:
    """The server's loop (see the module's docstring)."""
    import zenfdi.orchestrator.lockstep.runner
    import zenfdi.orchestrator.run.folders  # noqa: F401 - what every child needs, imported once here

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    lock = threading.Lock()
    waiters = []

    def answer(message: dict[str, Any]) -> None:
        with lock:
            sys.stdout.write(json.dumps(message) + "\n")
            sys.stdout.flush()

    def wait(pid: int) -> None:
        _, status = os.waitpid(pid, 0)
        answer({"ended": pid, "code": os.waitstatus_to_exitcode(status)})

    for line in sys.stdin:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            code = 1
            try:
                code = lockstep_run(request["source"], request["out"], request["output"])
            finally:
                os._exit(code)
        answer({"started": pid})
        waiter = threading.Thread(target=wait, args=(pid,), daemon=True)
        waiter.start()
        waiters.append(waiter)
    for waiter in waiters:
        waiter.join()


class ForkServer:
    """The campaign's side: start the server, fork runs from it, wait for their exit codes."""

    def __init__(self) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-c", "from zenfdi.orchestrator.campaign.forks import serve; serve()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self._request = threading.Lock()
        self._started: list[int] = []
        self._arrived = threading.Condition()
        self._codes: dict[int, int] = {}
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        if self.process.stdout is None:
            return
        for line in self.process.stdout:
            message = json.loads(line)
            with self._arrived:
                if "started" in message:
                    self._started.append(message["started"])
                else:
                    self._codes[message["ended"]] = message["code"]
                self._arrived.notify_all()
        with self._arrived:  # the server is gone: every run it had is over
            self._codes.setdefault(-1, -1)
            self._arrived.notify_all()

    def start(self, source: Path, out: Path, output: Path) -> int:
        """Fork one run; its PID."""
        if self.process.stdin is None:
            raise RuntimeError("the fork server has no input")  # internal: Popen was given stdin=PIPE
        with self._request:
            self.process.stdin.write(json.dumps({"source": str(source), "out": str(out), "output": str(output)}) + "\n")
            self.process.stdin.flush()
            with self._arrived:
                self._arrived.wait_for(lambda: bool(self._started) or -1 in self._codes)
                if not self._started:
                    raise RuntimeError("the fork server ended")  # internal: it only ends when asked
                return self._started.pop(0)

    def wait(self, pid: int) -> int:
        """The run's exit code, once it has ended."""
        with self._arrived:
            self._arrived.wait_for(lambda: pid in self._codes or -1 in self._codes)
            return self._codes.pop(pid, -1)

    def close(self) -> None:
        """No more runs: the server waits for its children and exits."""
        if self.process.stdin is not None:
            self.process.stdin.close()
        self.process.wait()
