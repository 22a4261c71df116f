"""The one fork server: a process that has imported what its children run once (like
multiprocessing's forkserver) and forks each child on request, so that a child costs its own work and
not the interpreter's start and imports again (≈ 0.5-1 s of CPU each). Two uses: the plant and the
agents of an emulator run (``children.ForkLauncher``), and the lockstep runs of a campaign
(``zenfdi.orchestrator.campaign.forks``).

    python -m zenfdi.processes.forkserver --parent PID --socket FD --entry MODULE:FUNCTION [--preload MODULE]...

The client (:class:`ForkServer`) starts it with one end of a ``SOCK_SEQPACKET`` Unix socket pair as
file descriptor FD. Each request is one JSON message ``{"name": ..., "argv": [...], "login":
"user:password" | null}`` carrying one file descriptor, the write end of the child's output. The
server forks; the child runs ``FUNCTION(ARGV)`` (its exit code) with its output on that descriptor and
its own credentials (if any) in ``ZENFDI_CREDENTIALS`` of its environment, as an exec'd child would
have them. The server answers ``{"started": name, "pid": pid}``, then ``{"ended": pid, "code": code}``
when it has reaped that child (code: the exit status, or minus the signal that ended it, like
``subprocess``). The entry and the modules to preload are given by name, so that this shared room
imports no role.

No Zenoh session is open in the server: each child opens its own after the fork. The server may
import ``zenoh`` (safe to fork); the emulator's launcher sets ``OPENBLAS_NUM_THREADS`` in its
environment before numpy is imported, so that a child has one BLAS thread, not one per core.

Lifetime: the server gets SIGTERM when its client dies (parent-death signal, set by the client, and
checked here against ``--parent`` in case it died first); each child gets SIGTERM when the server
dies (set in the child after the fork, and checked). The server ignores Ctrl-C (the client stops its
children itself) and exits when its socket closes. Linux only (the parent-death signal, and
``pidfd_open`` to wait for children and requests in one loop).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import traceback
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Any, NoReturn

from zenfdi.deployment import CREDENTIALS_ENV
from zenfdi.errors import RunError
from zenfdi.processes.linux import PARENT_GONE, returncode_of, set_parent_death_signal

MAX_REQUEST = 1 << 16  # bytes of one JSON request
SERVER_GONE = -1  # exit code of a forked child whose server ended before telling how it ended

Entry = Callable[[list[str]], int]


def entry_point(name: str) -> Entry:
    """``MODULE:FUNCTION``, imported."""
    module, _, function = name.partition(":")
    found: Entry = getattr(importlib.import_module(module), function)
    return found


class Server:
    """The server's side: fork a child per request, tell when each has ended (see the module's docstring)."""

    def __init__(self, control: socket.socket, entry: Entry) -> None:
        self.control = control
        self.entry = entry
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
            except Exception:  # noqa: BLE001 (the child's own error, whatever it is: said on its output, as an exec'd child would)
                traceback.print_exc()
                sys.stderr.flush()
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
        self.send({"ended": pid, "code": returncode_of(status)})

    def become_child(self, request: dict[str, Any], output: int, launcher: int) -> int:
        """In the forked child: leave the server's descriptors, die with it, run the entry on ARGV."""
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
        try:
            code = self.entry(list(request["argv"]))
        except SystemExit as exc:  # argparse's own exit
            code = exc.code if isinstance(exc.code, int) else 2
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
        return code


def main(argv: list[str] | None = None) -> NoReturn:
    parser = argparse.ArgumentParser(prog="python -m zenfdi.processes.forkserver")
    parser.add_argument("--parent", type=int, required=True, help="PID of the client")
    parser.add_argument("--socket", type=int, required=True, help="descriptor of the request socket")
    parser.add_argument("--entry", required=True, help="MODULE:FUNCTION each child runs on its argv")
    parser.add_argument("--preload", action="append", default=[], help="a module to import before the first fork")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if os.getppid() != args.parent:  # the client set our parent-death signal; it may have died first
        os._exit(PARENT_GONE)
    control = socket.socket(fileno=args.socket)
    for module in args.preload:
        importlib.import_module(module)
    entry = entry_point(args.entry)
    gc.freeze()  # what the imports made stays out of the children's collections: fewer copied pages
    Server(control, entry).serve()
    os._exit(0)


class Forked:
    """A child forked by the server (a ``children.Handle``): its exit code comes from the server,
    which is its parent and reaps it."""

    def __init__(self, pid: int, ended: threading.Condition, codes: dict[int, int]) -> None:
        self._pid, self._ended, self._codes = pid, ended, codes

    @property
    def pid(self) -> int:
        return self._pid

    @property
    def returncode(self) -> int | None:
        return self._codes.get(self._pid)

    def poll(self) -> int | None:
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:  # not reaped yet, so the PID is still this child's
            os.kill(self._pid, sig)

    def wait(self, timeout: float | None = None) -> int:
        with self._ended:
            if not self._ended.wait_for(lambda: self._pid in self._codes, timeout):
                raise subprocess.TimeoutExpired(f"forked child {self._pid}", timeout or 0.0)
            return self._codes[self._pid]


class ForkServer:
    """The client's side: start the server at once (its imports overlap the client's own work), ask it
    for children, learn their PIDs and exit codes. The server ends with the client (its socket closes,
    or its parent-death signal); ``stdout`` is where the server's own output goes (``subprocess``)."""

    def __init__(
        self,
        entry: str,
        preload: Sequence[str],
        env: Mapping[str, str],
        stdout: int | IO[Any] | None = subprocess.PIPE,
    ) -> None:
        self.control, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        argv = ["--parent", str(os.getpid()), "--socket", str(theirs.fileno()), "--entry", entry]
        argv += [arg for module in preload for arg in ("--preload", module)]
        self.process = subprocess.Popen(
            [sys.executable, "-m", "zenfdi.processes.forkserver", *argv],
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=subprocess.STDOUT if stdout == subprocess.PIPE else None,
            env=dict(env),
            pass_fds=(theirs.fileno(),),
            preexec_fn=set_parent_death_signal,  # noqa: PLW1509 - prctl only: async-signal-safe
            text=True,
            errors="replace",
        )
        theirs.close()
        self.ended = threading.Condition()
        self.codes: dict[int, int] = {}
        self._forked: set[int] = set()
        self._started: deque[dict[str, Any]] = deque()
        self.gone = False
        self._replies = threading.Thread(target=self._read_replies, daemon=True, name="fork-server-replies")
        self._replies.start()

    def _read_replies(self) -> None:
        while True:
            try:
                data = self.control.recv(MAX_REQUEST)
            except OSError:
                data = b""
            if not data:
                break
            reply = json.loads(data)
            with self.ended:
                if "ended" in reply:
                    self.codes[reply["ended"]] = reply["code"]
                else:
                    if "pid" in reply:
                        self._forked.add(reply["pid"])
                    self._started.append(reply)
                self.ended.notify_all()
        with self.ended:  # the server is gone, and its children with it (their parent-death signal)
            self.gone = True
            for pid in self._forked:
                self.codes.setdefault(pid, SERVER_GONE)
            self.ended.notify_all()

    def request(self, name: str, argv: list[str], login: str | None, output: int) -> None:
        """Ask for child ``name`` running the entry on ``argv``, its output on descriptor ``output``
        (closed here: the child has its own copy)."""
        message = json.dumps({"name": name, "argv": argv, "login": login})
        try:
            socket.send_fds(self.control, [message.encode()], [output])
        except OSError as exc:
            raise RunError(f"expected the fork server to take a request for {name} but it is gone ({exc})") from None
        finally:
            os.close(output)

    def started(self, timeout: float | None) -> dict[str, Any] | None:
        """The answer to the oldest request still unanswered (``{}`` if the server is gone), None if it
        did not come within ``timeout`` s."""
        with self.ended:
            if not self.ended.wait_for(lambda: bool(self._started) or self.gone, timeout):
                return None
            return self._started.popleft() if self._started else {}

    def child(self, pid: int) -> Forked:
        """The handle of forked child ``pid``."""
        return Forked(pid, self.ended, self.codes)

    def close(self) -> None:
        """No more children: the server's socket is shut (it exits, and its children with it)."""
        with contextlib.suppress(OSError):  # shut down, not only closed: that also wakes the reply reader
            self.control.shutdown(socket.SHUT_RDWR)
        self.control.close()
        try:
            self.process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


if __name__ == "__main__":
    main()
