"""Access control on real Zenoh routers: attacks against a live run, and mutual TLS with
certificate names as subjects. Attackers use sessions of their own (a session's own subscribers
receive what it publishes whatever the router says), and every "receives nothing" has a control
beside it that receives something, so that no check passes for want of traffic."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import CONFIGS, scenario_variant
from tests.support.certs import make_team
from tests.support.processes import Zenfdi
from zenfdi.access import INJECT, robot_user
from zenfdi.bus.connection import Login
from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.deployment import CREDENTIALS_ENV, AclFolder, read_acl, tls_files
from zenfdi.endpoints import free_port
from zenfdi.errors import RunError
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

pytestmark = pytest.mark.integration

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
SHORT_FAULTS = "[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 10.0}, {robot: 2, kind: stop, start: 12.0}]"
SHORT = ["--set", "duration=24", "--set", f"faults={SHORT_FAULTS}"]


def lockstep_short(tmp_path: Path):
    scenario = scenario_variant(
        duration=24.0,
        faults=[
            {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 10.0},
            {"robot": 2, "kind": "stop", "start": 12.0},
        ],
    )
    return simulate(scenario, tmp_path / "lockstep", figures=False)


def assert_detects_like_lockstep(summary: dict, tmp_path: Path) -> None:
    """Both paper faults flagged by every observer, no false alarm, delays as in the lockstep runner."""
    assert summary["false_alarms"] == [], summary["false_alarms"]
    assert all(f["detected_by_all"] for f in summary["faults"]), [f["detected_by"] for f in summary["faults"]]
    for emulated, ideal in zip(summary["faults"], lockstep_short(tmp_path).faults, strict=True):
        assert emulated["robot"] == ideal.robot
        assert abs(emulated["delay"]["median"] - ideal.delay.median) < 1.0, (emulated["delay"], ideal.delay)


def client(endpoint: str, login: Login | None, wait: float = 10.0, tls=None) -> ZenohBus:
    return ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login, tls=tls), wait=wait)


def policed_run(tmp_path: Path, processes: list[int], run_id: str) -> tuple[AclFolder, str, Path, Zenfdi]:
    """A short paper run of id ``run_id`` with the access control of `zenfdi acl`: (its acl folder, the
    router's endpoint, the results folder, the run)."""
    acl_dir = tmp_path / "acl"
    made = Zenfdi("acl", SCENARIO, "--run-id", run_id, "--out", str(acl_dir), registry=processes)
    assert made.wait(timeout=30) == 0, made.lines
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "run"
    run = Zenfdi(
        "run", SCENARIO, "--acl", str(acl_dir), "--listen", endpoint, "--out", str(out), "--no-figures", *SHORT,
        registry=processes,
    )  # fmt: skip
    return read_acl(acl_dir), endpoint, out, run


def test_attacks_on_a_live_run_fail_and_it_detects_the_paper_faults(tmp_path, processes):
    acl, endpoint, out, run = policed_run(tmp_path, processes, "attack")
    passwords = {line.split(":", 1)[1] for line in acl.users_file.read_text().splitlines()}
    children = run.child_pids()
    for name, pid in children.items():  # what `ps` shows holds no password; each child has its own only
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode()
        assert not any(p in argv for p in passwords), name
        environ = dict(
            item.split("=", 1) for item in Path(f"/proc/{pid}/environ").read_bytes().decode().split("\0") if "=" in item
        )
        if name == "launcher" or CREDENTIALS_ENV not in environ:  # forked: its login came over the launcher's socket
            assert not any(p in "\0".join(environ.values()) for p in passwords), name
            continue
        user = "plant" if name == "plant" else robot_user(int(name.split("-")[1]))
        assert environ[CREDENTIALS_ENV] == acl.login(user).line(), name
    run.expect(r"run attack: router on .*, access control from the graph", 1)
    run.expect(r"t = 0 at ([0-9.]+)", 60)

    # no credentials, or a wrong password: no session at all
    for login in (None, Login(robot_user(3), "not-the-password"), Login("intruder", "x")):
        with pytest.raises(RunError, match="could not open a session"):
            client(endpoint, login, wait=1.0)

    robot3 = acl.login(robot_user(3))  # robot 3 hears robot 2 only (arcs 1->2, 2->3, 3->4, 4->5, 5->1, 4->2)
    keys = Keys("attack")
    # three sessions: a session's own subscribers also get what its allowed ones bring in
    with client(endpoint, robot3) as control, client(endpoint, robot3) as spy, client(endpoint, robot3) as talker:
        allowed = control.subscribe(keys.y(2), depth=10_000)  # its in-neighbour: the control
        spied = {
            expr: spy.subscribe(expr, depth=10_000)
            for expr in (keys.y(1), f"{keys.root}/robot/*/y", f"{keys.root}/**", keys.pose(1), keys.alarms)
        }
        forged = msg.encode(msg.Estimate(Header(1, 10**9, 1.0, time.time()), np.zeros(10)))
        for key in (keys.y(1), keys.stop, keys.cmd(1), keys.y(3)):
            talker.advertise(key)
        deadline = time.time() + 3.0
        while time.time() < deadline:
            talker.publish(keys.y(1), forged)  # on robot 1's key: must never reach robot 2
            talker.publish(keys.y(1), b"\xc1 junk")
            talker.publish(keys.stop, msg.encode(msg.Stop()))  # would end the run
            talker.publish(keys.cmd(1), b"\xc1 junk")
            talker.publish(keys.y(3), b"\xc1 junk")  # the control: its own key, robot 4 counts the junk
            time.sleep(0.05)
        assert len(allowed.drain()) > 50  # the control: its in-neighbour's estimates arrive
        received = {expr: len(s.drain()) for expr, s in spied.items()}
    assert set(received.values()) == {0}, received

    stop_robot_1 = msg.encode(msg.InjectRequest(action="fault", entry={"robot": 1, "kind": "stop"}))
    with client(endpoint, robot3) as injector:
        assert injector.fetch(keys.inject, timeout=2.0, payload=stop_robot_1) is None  # nobody answers robot 3
    common = ["--run", "attack", "--connect", endpoint]
    allowed = Zenfdi(
        "inject", *common, "--credentials", str(acl.credentials(INJECT)), "link", "{from: 1, to: 2}",
        registry=processes,
    )  # fmt: skip
    assert allowed.wait(timeout=30) == 0 and "link 1->2 changed" in allowed.lines[-1], allowed.lines

    assert run.wait(timeout=120) == 0, "\n".join(run.lines[-20:])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is None and summary["recorded_until"] > 23.0  # the forged stop did nothing
    assert [e["what"] for e in summary["timeline"]] == ["link_changed"]  # no fault came in with robot 3's key
    agents = summary["dropped"]["agents"]
    assert agents["2"]["by_kind"].get("y", 0) == 0, agents["2"]  # nothing of the attacker reached robot 2
    assert summary["agents"]["2"]["links"]["1"]["stale"] == 0  # the forged sequence number never arrived
    assert agents["4"]["by_kind"].get("y", 0) > 20, agents["4"]  # the control: junk on robot/3/y did
    assert summary["dropped"]["plant"]["by_kind"].get("cmd", 0) == 0
    assert_detects_like_lockstep(summary, tmp_path)


@pytest.fixture(scope="module")
def certificates(tmp_path_factory) -> Path:
    users = [robot_user(1), robot_user(2), "plant", "orchestrator", "inject"]
    return make_team(tmp_path_factory.mktemp("certs"), users, {"router-main": ()})


def test_mutual_tls_with_certificate_names_as_subjects(tmp_path, processes, certificates):
    acl_dir = tmp_path / "acl"
    made = Zenfdi("acl", SCENARIO, "--run-id", "tls", "--tls", "mutual", "--out", str(acl_dir), registry=processes)
    assert made.wait(timeout=30) == 0, made.lines
    acl = read_acl(acl_dir)
    endpoint = f"tls/localhost:{free_port()}"
    router = Zenfdi(
        "router", "--acl", str(acl_dir), "--tls", str(certificates), "--listen", endpoint, registry=processes
    )
    router.expect("router \\| listening on .* access control of run tls", 30)
    keys = Keys("tls")
    robot1, robot2 = acl.login(robot_user(1)), acl.login(robot_user(2))
    own = {user: tls_files(str(certificates), user) for user in (robot_user(1), robot_user(2))}
    with pytest.raises(RunError):  # the right password, but no certificate to present
        client(endpoint, robot2, wait=1.0, tls=tls_files(str(certificates), "nobody"))
    with (
        client(endpoint, robot1, tls=own[robot_user(1)]) as publisher,
        client(endpoint, robot2, tls=own[robot_user(2)]) as receiver,
        client(endpoint, robot2, tls=own[robot_user(1)]) as impostor,  # robot 2's password, robot 1's certificate
    ):
        honest, crossed = receiver.subscribe(keys.y(1), depth=1000), impostor.subscribe(keys.y(1), depth=1000)
        publisher.advertise(keys.y(1))
        got: list = []
        deadline = time.monotonic() + 10.0
        while len(got) < 20 and time.monotonic() < deadline:
            publisher.publish(keys.y(1), b"y1")
            got += honest.drain()
            time.sleep(0.02)
        assert len(got) >= 20
        assert crossed.drain() == []  # a subject needs both the user name and the certificate's name
    router.signal(2)
    assert router.wait(timeout=10) == 0
