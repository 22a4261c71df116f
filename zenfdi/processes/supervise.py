"""One run as a supervised process group, so that it never outlives the Dask worker that started it.

    python -m zenfdi.processes.supervise --parent PID -- COMMAND...

An emulator run is a tree of processes (orchestrator, plant, agents). When a worker dies, a plain
subprocess and its children are re-parented and keep running; a parent-death signal set on the
command reaches only its first process. So the worker starts this small supervisor instead, with a
pipe on its stdin. The supervisor

- sets its own parent-death signal (SIGTERM) and checks that its parent is still ``PID`` (the
  worker could have died before the signal was set);
- becomes a child subreaper, so that descendants whose parent dies are re-parented to it, not to init;
- runs COMMAND in a new session (its own process group), stdin from /dev/null;
- ends that group (SIGTERM, then SIGKILL after :data:`GRACE_S`) and every descendant left when its
  stdin reaches end of file (the worker closed the pipe, or died), on SIGTERM or SIGINT, or when its
  parent changes;
- exits with COMMAND's exit code (128 + the signal if it died of one), or :data:`STOPPED` if it had
  to end it.

Linux only for the two ``prctl`` calls; elsewhere the pipe alone tells it that the worker is gone.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import threading
from types import FrameType
from typing import NoReturn

import psutil

from zenfdi.processes.linux import PARENT_GONE, become_subreaper, set_parent_death_signal, shell_code

GRACE_S = 3.0  # between SIGTERM and SIGKILL of the run's group; an emulator run stops its children in < 5 s
POLL_S = 0.2  # how often the parent is checked
STOPPED = 128 + signal.SIGTERM


def watch_pipe(stop: threading.Event) -> None:
    """Set ``stop`` when stdin reaches end of file (raw reads: a buffered stdin would block interpreter exit)."""
    with contextlib.suppress(OSError):
        while os.read(0, 1024):
            pass
    stop.set()


def signal_group(group: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):  # the group is already empty
        os.killpg(group, sig)


def end_run(child: subprocess.Popen[bytes], grace: float) -> None:
    """SIGTERM the run's process group, SIGKILL it after ``grace`` s, then every descendant left.

    Descendants that left the group (a new session) and lost their parent were re-parented to this
    subreaper, so they are found among its own descendants.
    """
    if child.poll() is None:
        signal_group(child.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.wait(timeout=grace)
    signal_group(child.pid, signal.SIGKILL)
    left = psutil.Process().children(recursive=True)
    for process in left:
        with contextlib.suppress(psutil.Error):
            process.kill()
    psutil.wait_procs(left, timeout=GRACE_S)
    child.wait()


def main(argv: list[str] | None = None) -> NoReturn:
    parser = argparse.ArgumentParser(prog="python -m zenfdi.processes.supervise")
    parser.add_argument("--parent", type=int, required=True, help="PID of the process that must stay alive")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND...")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("expected a command after -- but found none")
    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    set_parent_death_signal()
    become_subreaper()
    if os.getppid() != args.parent:
        os._exit(PARENT_GONE)
    child = subprocess.Popen(command, stdin=subprocess.DEVNULL, start_new_session=True)
    threading.Thread(target=watch_pipe, args=(stop,), daemon=True, name="pipe").start()
    while child.poll() is None and not stop.is_set():
        if os.getppid() != args.parent:
            break
        stop.wait(POLL_S)
    stopped = child.poll() is None
    end_run(child, GRACE_S)  # when the command has finished: whatever it left behind
    # os._exit: the pipe thread may still be blocked in a read
    os._exit(STOPPED if stopped else shell_code(child.returncode))


if __name__ == "__main__":
    main()
