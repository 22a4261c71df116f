"""Endpoints on real processes: what can never work fails at once with one line, a port 0 becomes
the real port (printed and used), and Ctrl-C ends a process still waiting for its router."""

from __future__ import annotations

import signal
import socket

import pytest

from tests.conftest import CONFIGS
from tests.support.processes import Zenfdi
from zenfdi.endpoints import free_port

pytestmark = pytest.mark.integration

SCENARIO = str(CONFIGS / "paper-simulation.yaml")


def test_a_busy_port_fails_the_router_at_once_not_after_its_retries(processes):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        router = Zenfdi("router", "--listen", endpoint, "--wait", "120", registry=processes)
        assert router.wait(timeout=60) == 2  # well before the 120 s it would retry a router that is not up
    assert any(f"--listen {endpoint}: expected a free port" in line for line in router.lines), router.lines


def test_port_0_gives_the_router_a_real_port_that_clients_reach(processes):
    router = Zenfdi("router", "--listen", "tcp/127.0.0.1:0", registry=processes)
    port = int(router.expect(r"listening on tcp/127\.0\.0\.1:(\d+)", 30).group(1))
    assert port > 0
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    with ZenohBus.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]), wait=10.0):
        pass
    router.signal(signal.SIGINT)
    assert router.wait(timeout=10) == 0


def test_a_run_listening_on_port_0_runs_on_the_port_it_prints(processes, tmp_path):
    run = Zenfdi(
        "run", SCENARIO, "--out", str(tmp_path / "out"), "--listen", "tcp/127.0.0.1:0", "--no-figures",
        "--set", "duration=2", "--set", "faults=[]", registry=processes,
    )  # fmt: skip
    run.child_pids()
    port = int(run.expect(r"router on tcp/127\.0\.0\.1:(\d+)", 60).group(1))
    assert port > 0
    assert run.wait(timeout=120) == 0
    assert (tmp_path / "out" / "summary.json").is_file()


def test_ctrl_c_ends_an_agent_still_waiting_for_its_router(processes):
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    agent = Zenfdi(
        "agent", "--robot", "1", "--run", "lonely", "--connect", nowhere, "--wait", "120", "--log-level", "info",
        registry=processes,
    )  # fmt: skip
    agent.expect(r"no session for agent 1 yet", 60)
    agent.signal(signal.SIGINT)
    assert agent.wait(timeout=10) == 130
