"""The launcher that forks the plant and the agents of an emulator run from one process that has
imported them once (like multiprocessing's forkserver), so that each child costs its own work and not
the interpreter's start and imports again (≈ 0.5-1 s of CPU each).

    python -m zenfdi.processes.forkserver --parent PID --socket FD

The orchestrator (``zenfdi/processes/children.py``: :class:`ForkLauncher`) starts it with one end of a
``SOCK_SEQPACKET`` Unix socket pair as file descriptor FD. Each request is one JSON message
``{"name": ..., "argv": [...], "login": "user:password" | null}`` carrying one file descriptor, the
write end of the child's output pipe. The launcher forks; the child becomes ``zenfdi ARGV`` with its
output on that pipe and its own credentials (if any) in ``ZENFDI_CREDENTIALS`` of its environment, as
an exec'd child would have them. The launcher answers ``{"started": name, "pid": pid}``, then
``{"ended": pid, "code": code}`` when it has reaped that child (code: the exit status, or minus the
signal that ended it, like ``subprocess``).

No Zenoh session is open in the launcher: each child opens its own after the fork. The launcher
imports ``zenoh`` (safe to fork) with ``OPENBLAS_NUM_THREADS`` set by the orchestrator before numpy
is imported, so that a child has one BLAS thread, not one per core.

Lifetime: the launcher gets SIGTERM when the orchestrator dies (parent-death signal, set by the
orchestrator, and checked here against ``--parent`` in case it died first); each child gets SIGTERM
when the launcher dies (set in the child after the fork, and checked). The launcher ignores Ctrl-C
(the orchestrator stops its children itself) and exits when its socket closes. Linux only (the
parent-death signal, and ``pidfd_open`` to wait for children and requests in one loop).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import selectors
import signal
import socket
import sys
from typing import Any, NoReturn

from zenfdi.deployment import CREDENTIALS_ENV

MAX_REQUEST = 1 << 16  # bytes of one JSON request
PARENT_GONE = 99  # exit code when the process to stay with was already gone


def set_parent_death_signal() -> None:
    import ctypes

    PR_SET_PDEATHSIG = 1  # noqa: N806 - the name of <linux/prctl.h>
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def preload() -> None:
    """Import what every child runs, once, before the first fork."""
    import zenfdi.agents.process
    import zenfdi.bus.zenoh_bus
    import zenfdi.cli
    import zenfdi.plant.process  # noqa: F401


def exit_code(status: int) -> int:
    return os.waitstatus_to_exitcode(status)


class Server:
    def __init__(self, control: socket.socket) -> None:
        self.control = control
        self.selector = selectors.DefaultSelector()
        self.selector.register(control, selectors.EVENT_READ, None)
        self.pidfds: dict[int, int] = {}  # child PID -> its pidfd

    def send(self, message: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):  # the orchestrator is gone: nobody to tell
            self.control.send(json.dumps(message).encode())

    def serve(self) -> None:
        while True:
            for key, _ in self.selector.select():
                if key.data is None:
                    if not self.take_request():
                        return
                else:
                    self.reap(key.data)

    def take_request(self) -> bool:
        """Fork the child of one request; False at the end of the socket."""
        try:
            data, fds, _flags, _addr = socket.recv_fds(self.control, MAX_REQUEST, 1)
        except OSError:
            return False
        if not data:
            for fd in fds:
                os.close(fd)
            return False
        request = json.loads(data)
        if len(fds) != 1:
            for fd in fds:
                os.close(fd)
            self.send({"failed": request.get("name"), "error": f"expected 1 output descriptor, found {len(fds)}"})
            return True
        output = fds[0]
        sys.stdout.flush()
        sys.stderr.flush()
        launcher = os.getpid()
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = self.become_child(request, output, launcher)
            finally:
                os._exit(code)
        os.close(output)
        pidfd = os.pidfd_open(pid)
        self.pidfds[pid] = pidfd
        self.selector.register(pidfd, selectors.EVENT_READ, pid)
        self.send({"started": request["name"], "pid": pid})
        return True

    def reap(self, pid: int) -> None:
        pidfd = self.pidfds.pop(pid)
        self.selector.unregister(pidfd)
        os.close(pidfd)
        _, status = os.waitpid(pid, 0)
        self.send({"ended": pid, "code": exit_code(status)})

    def become_child(self, request: dict[str, Any], output: int, launcher: int) -> int:
        """In the forked child: leave the launcher's descriptors, die with it, run ``zenfdi ARGV``."""
        self.selector.close()
        self.control.close()
        for pidfd in self.pidfds.values():
            os.close(pidfd)
        set_parent_death_signal()
        if os.getppid() != launcher:
            return PARENT_GONE
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.dup2(output, 1)
        os.dup2(output, 2)
        os.close(output)
        os.environ.pop(CREDENTIALS_ENV, None)
        if request.get("login"):
            os.environ[CREDENTIALS_ENV] = request["login"]
        from zenfdi.cli import main

        try:
            code = main(list(request["argv"]))
        except SystemExit as exc:  # argparse's own exit
            code = exc.code if isinstance(exc.code, int) else 2
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
        return code


def main(argv: list[str] | None = None) -> NoReturn:
    parser = argparse.ArgumentParser(prog="python -m zenfdi.processes.forkserver")
    parser.add_argument("--parent", type=int, required=True, help="PID of the orchestrator")
    parser.add_argument("--socket", type=int, required=True, help="descriptor of the request socket")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if os.getppid() != args.parent:  # the orchestrator set our parent-death signal; it may have died first
        os._exit(PARENT_GONE)
    control = socket.socket(fileno=args.socket)
    preload()
    gc.freeze()  # what the imports made stays out of the children's collections: fewer copied pages
    Server(control).serve()
    os._exit(0)


if __name__ == "__main__":
    main()
