"""A compromised robot against a live run with its default access control (issue 20): with robot 1's
credentials an attacker may publish only on robot 1's own keys, and what it says there must change
nothing that another process is recorded to have said or seen. Every forgery is dropped and counted by
its cause; the paper faults are detected as in the lockstep runner, with no false alarm; a flood on
robot 1's estimate key is counted to the last message that reached robot 2.

The checks themselves, one by one on the in-memory bus: tests/unit/zenfdi/test_plausibility.py."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.live.test_acl_live import assert_detects_like_lockstep, client, policed_run
from tests.unit.zenfdi.test_plausibility import stats
from zenfdi.access import robot_user
from zenfdi.orchestrator.run.status import START_LOG, wall_of
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

pytestmark = pytest.mark.integration

DT = 0.02  # the paper scenario's agent period
FLOOD = 19_980  # junk estimates in about 2 s, as in the issue


def test_a_compromised_robot_rewrites_nobodys_history_and_its_flood_is_counted(tmp_path, processes):
    acl, endpoint, out, run = policed_run(tmp_path, processes, "forge")
    run.child_pids()
    start_wall = wall_of(run.expect(START_LOG, 60).group(1))
    keys, scenario = Keys("forge"), scenario_variant(duration=24.0)
    robot1 = acl.login(robot_user(1))
    forged: dict[str, int] = {}

    def send(bus, key: str, payload: bytes, what: str) -> None:
        bus.publish(key, payload)
        forged[what] = forged.get(what, 0) + 1

    def alarm(sender: int, tick: int, seq: int | None = None, t: float | None = None) -> bytes:
        header = Header(sender, tick + 1 if seq is None else seq, tick * DT if t is None else t, time.time())
        return msg.encode(msg.AlarmChange(header, target=1, raised=True, residual=9.0, threshold=0.1))

    with client(endpoint, robot1) as talker:
        for key in (keys.alarm(1), keys.link_alarm(1), keys.stats(1), keys.cmd(1)):
            talker.advertise(key, must_arrive=True)
        talker.advertise(keys.y(1))
        while time.time() < start_wall + 1.0:
            time.sleep(0.02)
        for _ in range(20):  # 60 alarms of other observers, at possible times, as robot 1
            tick = round((time.time() - start_wall) / DT)
            for other in (2, 4, 5):
                send(talker, keys.alarm(1), alarm(other, tick), "alarm: wrong key")
            send(talker, keys.alarm(1), alarm(1, 0, seq=1, t=-1000.0), "alarm: off the tick grid")
            send(talker, keys.alarm(1), alarm(1, tick + 500), "alarm: from the future")
            send(talker, keys.alarm(1), alarm(1, tick, seq=2**64 - 1), "alarm: impossible sequence number")
            link = msg.LinkAlarmChange(Header(3, tick, tick * DT, time.time()), source=2, raised=True, age=9.0)
            send(talker, keys.link_alarm(1), msg.encode(link), "link_alarm: wrong key")
            report = stats(1, scenario, ticks=7)  # possible figures, but before the end
            send(talker, keys.stats(1), msg.encode(msg.AgentFinal(Header(1, 1, 0.0, 0.0), report)), "early")
            u = msg.Command(Header(1, 2**64 - 1, tick * DT, time.time()), np.zeros(2))
            send(talker, keys.cmd(1), msg.encode(u), "cmd: impossible sequence number")
            time.sleep(0.05)
        flood_start = time.monotonic()
        for k in range(FLOOD):
            talker.publish(keys.y(1), b"\xc1 junk")
            if k % 100 == 99:
                time.sleep(max(0.0, flood_start + 2.0 * k / FLOOD - time.monotonic()))
        flood_s = time.monotonic() - flood_start
        loss_5 = stats(1, scenario, ticks=1000, offered=100, lost=500)
        robot_2 = stats(2, scenario, ticks=1000)
        while run.process.poll() is None:  # up to the run's end: out of range, or another robot's
            if time.time() < start_wall + 23.0:  # surely heard: the recorder listens until after t = 24 s
                forged["range heard"] = forged.get("range heard", 0) + 1
            send(talker, keys.stats(1), msg.encode(msg.AgentFinal(Header(1, 1, 0.0, 0.0), loss_5)), "range")
            send(talker, keys.stats(1), msg.encode(msg.AgentFinal(Header(2, 1, 0.0, 0.0), robot_2)), "sender")
            time.sleep(0.05)

    assert run.wait(timeout=30) == 0, "\n".join(run.lines[-20:])
    summary = json.loads((out / "summary.json").read_text())
    assert_detects_like_lockstep(summary, tmp_path)  # nothing forged moved a detection or raised an alarm
    assert {(a["observer"]) for a in summary.get("false_alarms", [])} == set()
    recorder = summary["dropped"]["recorder"]["by_cause"]
    for cause in (
        "alarm: wrong key",
        "alarm: off the tick grid",
        "alarm: from the future",
        "alarm: impossible sequence number",
        "link_alarm: wrong key",
    ):
        assert recorder.get(cause) == forged[cause], (cause, recorder, forged)
    early, beyond = recorder.get("stats: final report before the end", 0), recorder.get("stats: out of range", 0)
    assert forged["early"] + forged["range heard"] <= early + beyond <= forged["early"] + forged["range"], forged
    assert beyond >= 1, (recorder, forged)  # the end came: out of range, not early any more
    assert forged["range heard"] <= recorder.get("stats: wrong sender", 0) <= forged["sender"], (recorder, forged)
    assert summary["agents"]["1"]["ticks"] >= 1150 and summary["agents"]["2"]["ticks"] >= 1150  # the genuine ones
    assert all(link["measured_loss"] in (None, 0.0) for link in summary["network"]["links"].values())
    plant = summary["dropped"]["plant"]["by_cause"]
    assert plant.get("cmd: impossible sequence number") == forged["cmd: impossible sequence number"], plant
    robot2 = summary["dropped"]["agents"]["2"]["by_cause"]
    counted = robot2.get("y: undecodable", 0) + robot2.get("y: queue full", 0)
    print(f"flood: {FLOOD} junk estimates in {flood_s:.2f} s, {counted} counted by robot 2: {robot2}")
    assert counted >= 0.99 * FLOOD, (counted, robot2)
