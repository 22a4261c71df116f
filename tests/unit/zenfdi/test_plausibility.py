"""What a sender can have said by now (zenfdi.plausibility), at the recorder and the plant, on the
in-memory bus: each forgery of issue 20 is dropped and counted by its cause, and the genuine messages
beside it are recorded as sent. The same attacks on a live run: tests/live/test_forgery_live.py."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import scenario_variant
from zenfdi.bus.memory import MemoryBus
from zenfdi.errors import ImplausibleError
from zenfdi.orchestrator.run.recorder import Recorder
from zenfdi.plausibility import Plausibility, agent_stats_problem, drained
from zenfdi.stats import AgentStats, DropCounter, Drops, LinkStats, Percentiles
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

DT = 0.02  # the paper scenario's agent period


@pytest.fixture
def setup(tmp_path):
    scenario = scenario_variant(duration=10.0)
    now: list[float | None] = [None]
    bus = MemoryBus()
    keys = Keys("forge")
    recorder = Recorder(bus, scenario, keys, tmp_path, clock=lambda: now[0])
    return scenario, bus, keys, recorder, now


def alarm(sender: int, tick: int, seq: int | None = None, t: float | None = None, target: int = 3) -> bytes:
    header = Header(sender, tick + 1 if seq is None else seq, tick * DT if t is None else t, 0.0)
    return msg.encode(msg.AlarmChange(header, target=target, raised=True, residual=1.0, threshold=0.5))


def stats(robot: int, scenario, ticks: int = 100, offered: int = 100, lost: int = 0) -> AgentStats:
    none = Percentiles(count=0)
    links = {
        str(j): LinkStats(
            received=max(0, offered - lost),
            stale=0,
            offered=offered,
            dropped_cut=0,
            dropped_loss=lost,
            duplicated=0,
            timed_out_ticks=0,
            latency_s=none,
            delay_s=none,
            age_s=none,
        )
        for j in scenario.in_neighbours(robot)
    }
    return AgentStats(
        robot=robot, ticks=ticks, catch_up_ticks=0, published=ticks, dropped=Drops(total=0), links=links,
        pose_age_s=none,
    )  # fmt: skip


def test_a_robot_cannot_raise_another_observers_alarm_nor_rewrite_its_own_past(setup):
    _scenario, bus, keys, recorder, now = setup
    now[0] = 5.0
    bus.publish(keys.alarm(1), alarm(1, 200))  # genuine: observer 1 at t = 4 s
    bus.publish(keys.alarm(1), alarm(2, 210))  # robot 1 speaks for observer 2
    bus.publish(keys.link_alarm(1), msg.encode(msg.LinkAlarmChange(Header(3, 210, 4.2, 0.0), 2, True, 1.0)))
    bus.publish(keys.alarm(1), alarm(1, 0, seq=1, t=-1000.0))  # before the start
    bus.publish(keys.alarm(1), alarm(1, 100))  # its own past, before its last message
    bus.publish(keys.alarm(1), alarm(1, 400))  # t = 8 s: from the future
    bus.publish(keys.alarm(1), alarm(1, 201, t=4.0123))  # off the tick grid
    bus.publish(keys.alarm(1), alarm(1, 205, seq=2**64 - 1))  # a sequence number no sender reached
    bus.publish(keys.alarm(2), alarm(2, 220))  # genuine: observer 2 at 4.4 s
    recorder.poll()
    assert [(a.observer, a.t) for a in recorder.alarm_events] == [(1, 4.0), (2, 4.4)]
    assert recorder.link_alarm_spans.listed(10) == []
    assert recorder.drops.summary().by_cause == {
        "alarm: wrong key": 1,
        "link_alarm: wrong key": 1,
        "alarm: off the tick grid": 2,
        "alarm: older than the sender's last": 1,
        "alarm: from the future": 1,
        "alarm: impossible sequence number": 1,
    }
    assert recorder.drops.total == 7


def test_one_final_report_per_process_from_the_end_of_the_run_on_with_possible_figures(setup):
    scenario, bus, keys, recorder, now = setup

    def final(robot: int, on: int, report: AgentStats) -> None:
        bus.publish(keys.stats(on), msg.encode(msg.AgentFinal(Header(robot, 10, 0.0, 0.0), report)))

    now[0] = 3.0
    final(1, 1, stats(1, scenario, ticks=7))  # early: a forged report before the end
    recorder.poll()
    now[0] = 10.1
    final(1, 1, stats(1, scenario, lost=500))  # measured loss 5.0
    final(2, 1, stats(2, scenario))  # robot 1 speaks for robot 2
    final(1, 1, stats(1, scenario, ticks=500))  # the genuine one
    final(1, 1, stats(1, scenario, ticks=9))  # late: a second report replaces nothing
    recorder.poll()
    assert recorder.agent_stats[1].ticks == 500 and set(recorder.agent_stats) == {1}
    assert recorder.drops.summary().by_cause == {
        "stats: final report before the end": 1,
        "stats: out of range": 1,
        "stats: wrong sender": 1,
        "stats: second final report": 1,
    }


def test_declared_end_opens_the_final_reports_of_an_interrupted_run(setup):
    scenario, bus, keys, recorder, now = setup
    now[0] = 3.0
    recorder.plausible.end()
    bus.publish(keys.stats(4), msg.encode(msg.AgentFinal(Header(4, 10, 0.0, 0.0), stats(4, scenario, ticks=150))))
    recorder.poll()
    assert recorder.agent_stats[4].ticks == 150 and recorder.drops.total == 0


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        ({"ticks": 10**9}, "ticks: expected at most 501"),
        ({"catch_up_ticks": 200}, "catch_up_ticks"),
        ({"links": {"9": None}}, "links: expected in-neighbours among"),
        ({"dropped": Drops(total=3)}, "dropped.total"),
    ],
)
def test_impossible_agent_figures_are_named(change, problem):
    scenario = scenario_variant(duration=10.0)
    report = stats(1, scenario)
    if "links" in change:
        change = {"links": {**report.links, "9": report.links["5"]}}
    assert problem in (agent_stats_problem(scenario, report.model_copy(update=change)) or "")
    assert agent_stats_problem(scenario, report) is None


def test_a_flood_is_counted_to_the_last_message_even_where_the_queue_lets_it_go():
    bus, drops = MemoryBus(), DropCounter()
    subscription = bus.subscribe("robot/1/y", depth=64)
    for _ in range(19_980):
        bus.publish("robot/1/y", b"\xc1 junk")
    kept = drained(subscription, "y", drops)
    for _key, _payload, _t in kept:
        drops.drop("y", "junk")
    assert len(kept) == 64 and drops.total == 19_980
    assert drops.summary().by_cause == {"y: queue full": 19_980 - 64, "y: undecodable": 64}
    assert drained(subscription, "y", drops) == [] and drops.total == 19_980  # counted once


def test_tick_checks_bind_the_owner_given_for_keys_without_a_number():
    checks = Plausibility(scenario_variant(duration=10.0), clock=lambda: 1.0)
    checks.tick_message("cmd", "zenfdi/r/robot/1/cmd", Header(1, 50, 49 * DT, 0.0), owner=1)
    with pytest.raises(ImplausibleError, match="impossible sequence number"):
        checks.tick_message("cmd", "zenfdi/r/robot/1/cmd", Header(1, 2**64 - 1, 49 * DT, 0.0), owner=1)
    with pytest.raises(ImplausibleError, match="wrong key"):
        checks.tick_message("cmd", "zenfdi/r/robot/1/cmd", Header(2, 50, 49 * DT, 0.0), owner=1)
    np.testing.assert_equal(checks.ending, False)
