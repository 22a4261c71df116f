"""The fork launcher (zenfdi/processes/children.py ForkLauncher, zenfdi/processes/forkserver.py): children forked
from one pre-imported process run the command they were given, with their own credentials only, report
their exit codes, end when asked, and die with the process that launched them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.support.processes import ROOT, pid_alive, wait_until
from zenfdi.bus.connection import Login
from zenfdi.endpoints import free_port
from zenfdi.processes.children import ForkLauncher, forking_supported

pytestmark = pytest.mark.skipif(not forking_supported(), reason="the fork launcher needs Linux")


def check_argv(robot: int) -> list[str]:
    """An agent that only describes itself (``--check``): who it would log in as."""
    return ["agent", "--robot", str(robot), "--run", "fork-test", "--connect", "tcp/127.0.0.1:7447", "--check"]


def waiting_argv(robot: int, port: int) -> list[str]:
    """An agent that waits (up to 60 s) for a router nobody runs."""
    return ["agent", "--robot", str(robot), "--run", "fork-test", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "60"]


def test_forked_children_run_their_command_with_their_own_credentials_and_report_exit_codes(processes):
    logins = {robot: Login(f"robot-{robot}", f"secret-{robot}-{os.getpid()}") for robot in (1, 2)}
    launcher = ForkLauncher([], wait=30.0, echo=False)
    processes.append(launcher.server.pid)
    try:
        children = [launcher.spawn(f"agent-{r}", check_argv(r), logins[r]) for r in (1, 2)]
        bad = launcher.spawn("agent-0", [*check_argv(1)[:2], "0", *check_argv(1)[3:-1]])  # --robot 0: refused
        processes.extend(child.pid for child in [*children, bad])
        assert len({launcher.server.pid, *(c.pid for c in [*children, bad])}) == 4
        for child in [*children, bad]:
            child.process.wait(timeout=30)
            assert child.reader is not None
            child.reader.join(timeout=5)
        for robot, child in zip((1, 2), children, strict=True):
            assert child.process.returncode == 0, list(child.tail)
            assert json.loads(child.tail[-1])["user"] == f"robot-{robot}"  # its own login, no one else's
        assert bad.process.returncode == 2
        assert bad.tail[-1].startswith("zenfdi agent: error: --robot: expected a robot number from 1")
        for place in ("cmdline", "environ"):  # nothing of the logins where other users can read it
            seen = Path(f"/proc/{launcher.server.pid}/{place}").read_bytes().decode()
            assert not any(login.password in seen for login in logins.values()), place
        assert launcher.exited() and {e.name for e in launcher.exited()} == {"agent-0", "agent-1", "agent-2"}
    finally:
        launcher.stop_all(grace=0.0)
    assert launcher.server.returncode == 0  # its socket closed: it ended by itself


def test_stop_all_ends_forked_children_that_do_not_end_by_themselves(processes):
    port = free_port()
    launcher = ForkLauncher([], wait=30.0, echo=False)
    processes.append(launcher.server.pid)
    try:
        children = [launcher.spawn(f"agent-{r}", waiting_argv(r, port)) for r in (1, 2)]
        processes.extend(child.pid for child in children)
        assert all(child.alive() for child in children)
    finally:
        how = launcher.stop_all(grace=0.0, step=1.0)
    assert set(how) == {"agent-1", "agent-2"} and set(how.values()) <= {"SIGINT", "SIGTERM", "SIGKILL"}, how
    assert not any(pid_alive(child.pid) for child in children)
    assert all(child.process.returncode is not None for child in children)
    assert not pid_alive(launcher.server.pid)


PARENT = """
import json, sys
from zenfdi.processes.children import ForkLauncher
launcher = ForkLauncher([], wait=30.0, echo=False)
argv = lambda r: ["agent", "--robot", str(r), "--run", "fork-test", "--connect", "tcp/127.0.0.1:{port}", "--wait", "60"]
children = [launcher.spawn(f"agent-{{r}}", argv(r)) for r in (1, 2)]
print(json.dumps([launcher.server.pid, *(c.pid for c in children)]), flush=True)
sys.stdin.read()
"""


def test_forked_children_and_their_launcher_die_with_the_process_that_launched_them(processes):
    script = textwrap.dedent(PARENT.format(port=free_port()))
    parent = subprocess.Popen(
        [sys.executable, "-c", script], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    processes.append(parent.pid)
    try:
        assert parent.stdout is not None
        pids = json.loads(parent.stdout.readline())
        processes.extend(pids)
        assert all(pid_alive(pid) for pid in pids)
        os.kill(parent.pid, signal.SIGKILL)
        assert wait_until(lambda: not any(pid_alive(pid) for pid in pids), 5.0)
    finally:
        parent.kill()
        parent.wait(timeout=10)
