"""Recovery on real Zenoh (docs/recovery.md): a live run with the access control of the graph (the
default), 30 % loss on every link: lost Y come back from their senders in time, and a robot that is
not an in-neighbour of the sender cannot ask it (while an in-neighbour, the control, can)."""

from __future__ import annotations

import json
import time

import pytest

from tests.conftest import CONFIGS
from tests.support.processes import Zenfdi, wait_until
from zenfdi.access import robot_user
from zenfdi.bus.connection import Login
from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.deployment import read_acl
from zenfdi.endpoints import free_port
from zenfdi.orchestrator.run.status import START_LOG, wall_of
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

pytestmark = pytest.mark.integration

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
RECOVERING = [
    "--set", "agents.reception=fixed_lag",
    "--set", "agents.recovery.enabled=true",
]  # fmt: skip
RUN = [
    "--set", "duration=8",
    "--set", "faults=[]",
    "--set", "thresholds.max_age=0.2",
    "--set", "thresholds.lag_window=0",
    "--set", "network.default={delay: 0.02, loss: 0.3}",
]  # fmt: skip


def client(endpoint: str, login: Login) -> ZenohBus:
    return ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login), wait=10.0)


def test_a_lost_y_is_recovered_live_and_only_an_in_neighbour_may_ask(tmp_path, processes):
    acl_dir = tmp_path / "acl"
    made = Zenfdi("acl", SCENARIO, *RECOVERING, "--run-id", "rec", "--out", str(acl_dir), registry=processes)
    assert made.wait(timeout=30) == 0, made.lines
    acl = read_acl(acl_dir)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "run"
    run = Zenfdi(
        "run", SCENARIO, *RECOVERING, *RUN, "--acl", str(acl_dir), "--listen", endpoint, "--out", str(out),
        "--no-figures", registry=processes,
    )  # fmt: skip
    start = wall_of(run.expect(START_LOG, 90).group(1))

    keys = Keys("rec")  # robot 1 is heard by robot 2 only (arcs 1->2, 2->3, 3->4, 4->5, 5->1, 4->2)
    # sessions of their own: a session's own subscribers also get what its allowed ones bring in
    with (
        client(endpoint, acl.login(robot_user(2))) as neighbour,
        client(endpoint, acl.login(robot_user(3))) as other,
        client(endpoint, acl.login(robot_user(3))) as spy,
    ):
        answers = neighbour.subscribe(keys.recovered(1, 2), depth=10_000)  # the control
        spied = [spy.subscribe(keys.recovered(1, k), depth=10_000) for k in (2, 3)]
        for key in (keys.recovery_request(1, 2), keys.recovery_request(1, 3)):
            other.advertise(key)
        neighbour.advertise(keys.recovery_request(1, 2))
        got: list[msg.Estimate] = []
        asked = 0

        def answered() -> bool:  # both ask robot 1 for its latest Y; robot 3 in its own name and in robot 2's
            nonlocal asked
            asked += 1
            newest = max(1, int((time.time() - start) / 0.02))  # Y_1^newest: published a period ago at least
            seqs = tuple(range(max(1, newest - 8), newest + 1))  # within the 32 robot 1 keeps
            neighbour.publish(
                keys.recovery_request(1, 2), msg.encode(msg.RecoveryRequest(Header(2, asked, 0, 0), seqs))
            )
            for key, sender in ((keys.recovery_request(1, 2), 2), (keys.recovery_request(1, 3), 3)):
                other.publish(key, msg.encode(msg.RecoveryRequest(Header(sender, asked, 0.0, 0.0), seqs)))
            got.extend(msg.decode(msg.Estimate, p, msg.Expect.robot(5, 1)) for _, p, _ in answers.drain())
            return len(got) >= 100

        assert wait_until(answered, timeout=20.0, interval=0.05), f"robot 1 sent its in-neighbour {len(got)} Y"
        assert all(e.header.t == (e.header.seq - 1) * 0.02 for e in got)  # Y_1 as robot 1 published them
        overheard = [len(s.drain()) for s in spied]  # while the control got its answers
    assert overheard == [0, 0], overheard

    assert run.wait(timeout=120) == 0, "\n".join(run.lines[-20:])
    summary = json.loads((out / "summary.json").read_text())
    recovery = summary["recovery"]
    assert recovery["requests"] > 50 and recovery["in_time"] > 20, recovery  # lost Y came back in time
    assert recovery["lost_request"] > 0 and recovery["lost_reply"] > 0  # the emulated link on both legs
    assert sum(link["recovered"] for a in summary["agents"].values() for link in a["links"].values()) > 20
    served = summary["agents"]["1"]["recovery"]
    assert served["served"] > 100 and served["refused"] == 0  # robot 3's requests never reached robot 1
