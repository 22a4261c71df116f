"""The process shells' machinery: deadlines and missed ticks, and runtime injection end to end on the memory bus."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import scenario_variant
from zenfdi.agents.node import AgentNode
from zenfdi.agents.thresholds.age import admit
from zenfdi.agents.thresholds.tables import thresholds_for
from zenfdi.bus.memory import MemoryBus
from zenfdi.injection import apply_change
from zenfdi.orchestrator.run.inject import InjectionDesk
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.scenario import LinkSettings
from zenfdi.shell import SLEEP_SLICE_S, FixedRate, StopFlag, handshake_every
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys
from zenfdi.wire.messages import runtime_fault


class FakeTime:
    """A clock that advances only when the loop sleeps, plus ``late`` s of extra time per sleep."""

    def __init__(self) -> None:
        self.now = 100.0
        self.late = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> bool:
        self.now += max(0.0, seconds) + self.late
        return False

    def __bool__(self) -> bool:
        return False


def test_fixed_rate_keeps_deadlines_and_counts_ticks_that_start_a_whole_period_late():
    clock = FakeTime()
    rate = FixedRate(start=100.0, period=0.1, stop=clock, clock=clock)  # type: ignore[arg-type]
    assert [rate.next_tick() for _ in range(3)] == [0, 1, 2]
    assert rate.missed == 0 and rate.lateness.largest < 1e-9
    clock.late = 0.35  # the process stalls: the next tick starts 3.5 periods after its deadline
    assert rate.next_tick() == 6
    assert rate.missed == 3 and rate.skips == [(6, 3)]
    clock.late = 0.0
    assert rate.next_tick() == 7  # and the deadlines did not drift
    assert abs(clock.now - (100.0 + 7 * 0.1)) < 1e-9


def test_injection_desk_refuses_bad_requests_and_queues_good_ones():
    scenario = scenario_variant()
    keys = Keys("desk")
    now: list[float | None] = [None]
    desk = InjectionDesk(scenario, keys, lambda: now[0])

    def ask(request: msg.InjectRequest) -> msg.InjectAnswer:
        return msg.decode(msg.InjectAnswer, desk.handle(msg.encode(request)), msg.Expect.process(5))

    fault = {"robot": 2, "kind": "stop"}
    assert ask(msg.InjectRequest(action="fault", entry=fault)).message == "the run has not started yet"
    now[0] = 4.2
    refused = ask(msg.InjectRequest(action="fault", entry={"robot": 9, "kind": "stop"}))
    assert not refused.ok and "expected a robot in 1..5 but found 9" in refused.message
    assert not ask(msg.InjectRequest(action="link", entry={"from": 1, "to": 3, "loss": 0.5})).ok  # not an arc
    assert not ask(msg.InjectRequest(action="end_fault", index=7)).ok
    added = ask(msg.InjectRequest(action="fault", entry=fault))
    assert added.ok and added.message == "fault 2 (stop on robot 2) from t = 4.2 s"
    assert ask(msg.InjectRequest(action="link", entry={"from": 1, "to": 2, "loss": 0.5})).ok
    outbox = desk.take_outbox()
    assert [key for key, _ in outbox] == [keys.fault_control, keys.link_control] and desk.take_outbox() == []
    change = msg.decode(msg.FaultChange, outbox[0][1], msg.Expect.process(5))
    assert change.action == "add" and change.fault.start == 4.2 and desk.injected == {2}
    assert [e["what"] for e in desk.timeline] == ["fault_injected", "link_changed"]


def test_runtime_changes_reach_the_node_that_owns_them():
    scenario = scenario_variant(faults=[])
    bus, keys = MemoryBus(), Keys("apply")
    age = admit(scenario, "lockstep")
    agent = AgentNode(bus, scenario, 2, thresholds_for(scenario, [1], age).row(1), keys, age)
    plant = PlantNode(bus, scenario, keys, plant_rng(scenario))
    silent = msg.FaultChange(action="add", fault=runtime_fault({"robot": 2, "kind": "silent", "start": 1.0}, 5))
    stop = msg.FaultChange(action="add", fault=runtime_fault({"robot": 2, "kind": "stop", "start": 1.0}, 5))
    for change in (silent, stop):
        apply_change(change, agent)
        apply_change(change, plant)
    assert [f.kind for f in agent.faults] == ["silent"]  # a message fault belongs to the agent
    assert [f.kind for f in plant.actuator_faults] == ["stop"]  # an actuator fault to the plant
    apply_change(msg.LinkChange(source=1, target=2, settings=LinkSettings(loss=1.0)), agent)
    apply_change(msg.LinkChange(source=4, target=5, settings=LinkSettings(loss=1.0)), agent)  # another receiver's link
    assert agent.link_models[1].settings.loss == 1.0 and agent.link_models[4].settings.loss == 0.0
    apply_change(msg.FaultChange(action="end", fault=stop.fault, end=3.0), plant)
    assert plant.actuator_faults[0].active(2.9) and not plant.actuator_faults[0].active(3.0)


def test_missed_ticks_are_stepped_late_with_the_data_at_hand():
    # an agent that missed ticks 1 and 2 steps them before tick 3, as an agent that ran them on time
    # with no new message would have: the discrete observer's index never jumps
    scenario = scenario_variant(faults=[])
    age = admit(scenario, "lockstep")
    table = thresholds_for(scenario, range(5), age)

    def run(ticks: list[int]) -> AgentNode:
        bus, keys = MemoryBus(), Keys("late")
        plant = PlantNode(bus, scenario, keys, plant_rng(scenario))
        nodes = [AgentNode(bus, scenario, i + 1, table.row(i), keys, age) for i in range(5)]
        plant.publish_poses(0.0, 0.0)
        for node in nodes:
            node.initialize(0.0)
        for tick in ticks:
            nodes[0].tick(tick, tick * scenario.agent_dt)
        return nodes[0]

    late, on_time = run([0, 3]), run([0, 1, 2, 3])
    assert late.ticks == on_time.ticks == 4 and late.catch_up_ticks == 2 and on_time.catch_up_ticks == 0
    assert late.state is not None and on_time.state is not None
    assert np.allclose(late.state.observer.y, on_time.state.observer.y, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "graph, count", [({"kind": "ring"}, 200), ({"kind": "ring"}, 100), ({"kind": "complete"}, 8), (None, 5)]
)
def test_staggered_ticks_leave_every_link_half_a_period_and_spread_over_less_than_one(graph, count):
    from zenfdi.agents.process import tick_phases

    overrides = {} if graph is None else {"graph": graph, "robots__count": count,
                                          "task__formation": [{"kind": "line", "spacing": 0.1}]}  # fmt: skip
    scenario = scenario_variant(**overrides)
    assert scenario.emulator.tick_phase == "staggered"  # the default: processes do not all wake at once
    phases, dt = tick_phases(scenario), scenario.agent_dt
    assert len(set(phases)) == count and phases.min() == 0.0 and phases.max() < dt  # one by one, within a period
    for j, i in scenario.listened_arcs():
        # Y_j of tick n, sent at n dt + phase_j, is used at tick n + 1, at (n + 1) dt + phase_i
        assert dt + phases[i - 1] - phases[j - 1] >= dt / 2
    if graph == {"kind": "ring"}:
        gaps = [abs(phases[i - 1] - phases[j - 1]) for j, i in scenario.listened_arcs()]
        assert max(gaps) <= 2 * min(1e-3, dt / count) + 1e-12  # neighbours are close in the order


def test_aligned_ticks_all_fall_on_the_period():
    from zenfdi.agents.process import tick_phase

    aligned = scenario_variant(emulator__tick_phase="aligned")
    assert {tick_phase(aligned, robot) for robot in range(1, 6)} == {0.0}


def test_the_orchestrator_counts_as_gone_once_its_token_stays_away_for_the_grace_and_at_once_after_the_start():
    from zenfdi.shell import OrchestratorWatch, StopFlag

    bus, keys, now = MemoryBus(), Keys("watch"), [0.0]
    stop = StopFlag()
    watch = OrchestratorWatch(bus, keys, stop, grace=5.0, clock=lambda: now[0])
    token = bus.declare_alive(keys.alive_orchestrator)
    watch.check()
    token.undeclare()  # a session to the router dropped during the start...
    now[0] = 4.9
    watch.check()
    assert not stop
    token = bus.declare_alive(keys.alive_orchestrator)  # ...and came back: nothing lost
    now[0] = 20.0
    watch.check()
    assert not stop
    token.undeclare()  # gone for good
    watch.check()
    now[0] = 25.0
    watch.check()
    assert stop.reason == "orchestrator gone"

    after = StopFlag()
    started = OrchestratorWatch(bus, keys, after, grace=5.0, clock=lambda: now[0])
    token = bus.declare_alive(keys.alive_orchestrator)
    started.check()
    started.started()
    token.undeclare()
    started.check()
    assert after.reason == "orchestrator gone"  # after the start: at once


@settings(max_examples=40, deadline=None)
@given(count=st.integers(2, 40), extra=st.lists(st.tuples(st.integers(1, 40), st.integers(1, 40)), max_size=30))
def test_the_tick_order_lists_every_robot_once_and_keeps_a_ring_within_two(count, extra):
    from zenfdi.agents.process import neighbour_order
    from zenfdi.graph import named_arcs

    ring = named_arcs("ring", count)
    arcs = ring + [(j, i) for j, i in extra if j <= count and i <= count]
    order = neighbour_order(arcs, count)
    assert sorted(order) == list(range(1, count + 1))
    position = {robot: n for n, robot in enumerate(neighbour_order(ring, count))}
    assert max(abs(position[j] - position[i]) for j, i in ring) <= 2


@pytest.mark.parametrize("count", [5, 200])
def test_before_the_start_a_team_repeats_its_initial_messages_at_most_500_times_a_second(count):
    # every agent repeats Y_i(0) and the plant the N poses of t = 0 for whoever subscribes late; a
    # large team spaces its repeats out so that they do not swamp a start-up that is already CPU-bound
    overrides = {} if count == 5 else {"graph": {"kind": "ring"}, "robots__count": count, "duration": 2.0,
                                       "task__formation": [{"kind": "line", "spacing": 0.1}]}  # fmt: skip
    scenario = scenario_variant(**overrides)
    bus, keys = MemoryBus(), Keys("repeats")
    poses = bus.subscribe(keys.pose(1), depth=1000)
    ys = bus.subscribe(keys.y(1), depth=1000)
    plant = PlantNode(bus, scenario, keys, plant_rng(scenario))
    age = admit(scenario, "lockstep")
    agent = AgentNode(bus, scenario, 1, thresholds_for(scenario, [0], age).row(0), keys, age)
    every, poll = handshake_every(count), 0.05  # s; the shells look at the bus every 50 ms
    for k in range(int(10.0 / poll)):  # 10 s of waiting for the start
        plant.publish_initial_poses(1000.0 + k * poll)
        agent.initialize(1000.0 + k * poll)
    pose_copies, y_copies = len(poses.drain()), len(ys.drain())
    assert every == (0.1 if count == 5 else 0.4) and every <= 1.0
    for copies in (pose_copies, y_copies):  # one copy of each every `every` s, rounded up to the polls
        assert 10.0 / (every + poll) <= copies <= 10.0 / every + 1
    for team in range(1, 2001):  # every team size: at most 500 Y a second up to 500 robots, at most 1 s apart
        assert 0.1 <= handshake_every(team) <= 1.0
        assert team / handshake_every(team) <= max(500.0, team / 1.0) + 1e-9


def test_a_stop_flag_sleep_ends_early_when_the_flag_is_set_and_runs_out_otherwise():
    flag = StopFlag()
    started = time.monotonic()
    assert flag.sleep(0.03) is False and time.monotonic() - started >= 0.03
    setter = threading.Timer(0.05, flag.set, args=("test",))
    setter.start()
    started = time.monotonic()
    try:
        assert flag.sleep(60.0) is True
    finally:
        setter.cancel()
        setter.join()
    # seen within a slice after it was set (a second of slack for a loaded machine), not after the minute
    assert time.monotonic() - started < 0.05 + SLEEP_SLICE_S + 1.0 and flag.reason == "test"
    assert flag.sleep(5.0) is True  # a set flag: at once


@pytest.mark.parametrize("seconds", [-1.0, 0.0, float("nan")])
def test_a_stop_flag_sleep_of_no_time_returns_at_once(seconds):
    assert StopFlag().sleep(seconds) is False
