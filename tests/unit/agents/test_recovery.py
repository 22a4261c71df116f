"""Recovery of a lost Y (agents/recovery.py, docs/recovery.md): the sender's history, the receiver's
request rule, the emulated link on both legs, who may ask, the messages against bad input, and, in
the lockstep runner, that it brings the ticks outside the guarantee down at 30 % loss."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support.acl_model import Check, matching_rule
from zenfdi.access import Mesh, process_grants, robot_user, router_access
from zenfdi.agents.reception import Reception, Wanted
from zenfdi.agents.recovery import Recovery, YHistory, plan_requests, wait_for
from zenfdi.agents.thresholds.age import admit
from zenfdi.bus.memory import MemoryBus
from zenfdi.errors import ScenarioError, WireError
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.orchestrator.results.alarm_log import read_alarm_log
from zenfdi.orchestrator.results.summary import LinkAlarmRecord
from zenfdi.plausibility import embedded_problem
from zenfdi.scenario import Scenario
from zenfdi.stats import DropCounter
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

DT = 0.02
KEYS = Keys("rec")
# paper graph: arcs 1->2, 2->3, 3->4, 4->5, 5->1, 4->2 (robot 2 hears 1 and 4; robot 1 is heard by 2 only)


def y_of(sender: int, seq: int, count: int = 5) -> msg.Estimate:
    """Y_sender^seq, carrying its own index."""
    return msg.Estimate(Header(sender, seq, (seq - 1) * DT, (seq - 1) * DT), np.full((count, 2), float(seq)))


RECOVERING = {
    "agents__reception": "fixed_lag",
    "agents__recovery": {"enabled": True},
    "thresholds__max_age": 0.2,
    "thresholds__lag_window": 0.0,
    "faults": [],
}


def recovering(**network: object) -> Scenario:
    return scenario_variant(**RECOVERING, **{f"network__{k}": v for k, v in network.items()})


class Pair:
    """Robot 2 (the receiver) and its in-neighbours 1 and 4 on one memory bus at run time ``now``."""

    def __init__(self, scenario: Scenario) -> None:
        self.now = 0.0
        self.bus = MemoryBus(clock=lambda: self.now)
        age = admit(scenario, "lockstep")
        self.receptions = {r: Reception(scenario, r, age) for r in (1, 2, 4)}
        self.drops = {r: DropCounter() for r in (1, 2, 4)}
        self.recovery = {
            r: Recovery(self.bus, scenario, KEYS, r, self.receptions[r], self.drops[r], "lockstep") for r in (1, 2, 4)
        }
        self.receiver = self.receptions[2]
        for j in (1, 4):
            self.receiver.links[j].hold(y_of(j, 0), counted=False)  # the initial estimates

    def publish(self, upto: int, skip: set[tuple[int, int]] = frozenset()) -> None:
        """Robots 1 and 4 publish Y^1..Y^upto; robot 2 gets all but ``skip`` (sender, seq)."""
        for seq in range(1, upto + 1):
            for j in (1, 4):
                self.recovery[j].published(y_of(j, seq))
                if (j, seq) not in skip:
                    self.receiver.links[j].hold(y_of(j, seq), counted=True)

    def tick(self, n: int) -> dict[int, int]:
        """Robot 2's tick n: collect, use, ask; the index of the Y used from each in-neighbour."""
        self.now = n * DT
        for j in (1, 4):
            self.recovery[2].collect(j, self.now, 0.0)
        heard, _ = self.receiver.inputs(self.now, None)
        self.recovery[2].ask(self.now, self.now)
        return {j: int(y[0, 0]) for j, y in zip(self.receiver.links, heard, strict=True)}


def test_the_history_keeps_the_last_y_published_and_serves_them_in_the_order_asked():
    history = YHistory(4)
    for seq in range(1, 8):
        history.add(y_of(1, seq))
    assert len(history) == 4  # bounded: Y^4..Y^7
    assert [e.header.seq for e in history.lookup((7, 2, 5, 5, 4, 9))] == [7, 5, 4]  # 2 forgotten, 9 never sent


def test_a_missing_y_is_asked_once_overdue_while_a_reply_can_still_be_used():
    wait = wait_for(recovering().network.default, DT, 0.0)
    assert wait == pytest.approx(DT)  # no delay, no jitter: one period
    want = Wanted(sender=1, seq=11, due=(11 + 9) * DT, last=(11 + 9) * DT)  # published at tick 10, D = 9
    plan = lambda t, trip=0.0, asked=None: plan_requests(  # noqa: E731
        [want], t, {1: 0.05}, {1: trip}, asked or {}, 4, 8, DT
    )
    assert plan(10 * DT + 0.04) == []  # not overdue yet: it may still be on its way
    assert plan(10 * DT + 0.05) == [(1, (11,))]
    assert plan(19 * DT) == [(1, (11,))]  # the reply, used from tick 20, is still of use
    assert plan(20 * DT) == []  # tick 20 is computed: too late
    assert plan(15 * DT, trip=0.1) == [(1, (11,))] and plan(16 * DT, trip=0.1) == []  # a 0.1 s round trip
    assert plan(12 * DT, asked={(1, 11): 11 * DT}) == []  # asked 1 tick ago: not again before 2 waits
    assert plan(16 * DT, asked={(1, 11): 11 * DT}) == [(1, (11,))]


def test_an_explicit_wait_replaces_the_derived_one():
    derived = Pair(recovering(default={"delay": 0.04, "jitter": {"kind": "uniform", "scale": 0.01}}))
    assert derived.recovery[2].waits == {1: pytest.approx(0.04 + 0.01 + DT), 4: pytest.approx(0.07)}
    given = Pair(scenario_variant(**{**RECOVERING, "agents__recovery": {"enabled": True, "wait": 0.1}}))
    assert given.recovery[2].waits == {1: 0.1, 4: 0.1}


def test_with_a_lag_window_only_a_y_the_window_cannot_cover_is_asked_for():
    wanted = [Wanted(1, s, (s + 9) * DT, (s + 11) * DT) for s in (13, 15, 16)]
    plan = lambda cover: plan_requests(wanted, 20 * DT, {1: DT}, {1: 0.0}, {}, 4, 8, DT, 2, cover)  # noqa: E731
    # K = 2: Y^s is not needed when one of Y^(s-2), Y^(s-1) is held or in use
    assert plan({1: (10, frozenset({12, 14}))}) == []  # 12 covers 13, 14 covers 15 and 16
    assert plan({1: (10, frozenset({12}))}) == [(1, (15, 16))]
    wanted = wanted[1:]  # Y^13 is in use: it covers Y^15 (lag D + 2 at its tick), not Y^16
    assert plan({1: (13, frozenset())}) == [(1, (16,))]
    assert plan_requests(wanted, 20 * DT, {1: DT}, {1: 0.0}, {}, 4, 8, DT) == [(1, (15, 16))]  # K = 0: all


def test_requests_are_bounded_per_tick_and_the_soonest_needed_go_first():
    wanted = [Wanted(j, s, (s + 9) * DT, (s + 9) * DT) for j in (1, 2, 3) for s in range(20, 5, -1)]
    plan = plan_requests(wanted, 20 * DT, dict.fromkeys((1, 2, 3), DT), dict.fromkeys((1, 2, 3), 0.0), {}, 2, 3, DT)
    # at most 2 requests of at most 3 Y each; Y^11.. have their last tick past, the rest soonest first
    assert plan == [(1, (12, 13, 14)), (2, (12, 13, 14))]


def test_a_lost_y_comes_back_from_its_sender_and_is_used_at_its_tick():
    pair = Pair(recovering())
    pair.publish(5, skip={(1, 3)})
    for n in range(1, 6):
        pair.tick(n)
    assert pair.recovery[2].stats().requests == 1  # Y_1^3 (sent at tick 2), asked once overdue at tick 3
    pair.publish(20)  # the rest arrives
    used = [pair.tick(n)[1] for n in range(6, 20)]
    assert used[:8] == [max(0, n - 9) for n in range(6, 14)] and 3 in used  # Y_1^3 played out at tick 12
    got = pair.recovery[2].stats()
    assert (got.requests, got.replies, got.in_time, got.too_late) == (1, 1, 1, 0)
    assert pair.receiver.links[1].recovered == 1
    served = pair.recovery[1].stats()
    assert served.served == 1 and served.served_bytes == got.reply_bytes == len(msg.encode(y_of(1, 3)))
    assert pair.recovery[4].stats().served == 0  # nothing was missing from robot 4


def test_the_emulated_link_delays_both_legs_and_a_recovered_y_counts_at_its_arrival():
    pair = Pair(recovering(default={"delay": 0.04}))  # a 0.08 s round trip
    pair.publish(5, skip={(1, 3)})
    asked_at = None
    for n in range(1, 8):
        pair.tick(n)
        if asked_at is None and pair.recovery[2].stats().requests:
            asked_at = n
    assert asked_at == 5  # Y_1^3 (sent at tick 2) overdue by 0.04 + 0.02 s at tick 5
    held = lambda: {e.header.seq for e in pair.receiver.links[1].held}  # noqa: E731
    pair.now = (asked_at + 4) * DT - 1e-6  # just before the round trip is over: not there
    pair.recovery[2].collect(1, pair.now, 0.0)
    assert 3 not in held()
    pair.now = (asked_at + 4) * DT
    pair.recovery[2].collect(1, pair.now, 0.0)
    assert 3 in held()
    assert pair.receiver.links[1].delay.largest == pytest.approx((asked_at + 4) * DT - 2 * DT)  # at arrival


def test_a_lossy_link_loses_retransmissions_too_each_leg_with_its_own_draws():
    pair = Pair(recovering(default={"loss": 0.5}))  # the test hands the Y over; only the legs draw
    missing = 0
    for n in range(1, 400):
        for j in (1, 4):
            pair.recovery[j].published(y_of(j, n))
            if j == 1 and n % 3 == 0:
                missing += 1
            else:
                pair.receiver.links[j].hold(y_of(j, n), counted=True)
        pair.tick(n)
    got = pair.recovery[2].stats()
    assert got.requests > missing  # asked again after a loss
    assert got.asked - 1 <= got.replies <= got.asked  # the transport brought all back (the last is pending)
    lost = got.lost_request + got.lost_reply
    assert 0.65 < lost / got.replies < 0.85  # 1 - 0.5 * 0.5 of them lost on one leg or the other
    assert 0.4 < got.lost_request / got.replies < 0.6  # the request leg draws first
    assert got.in_time + got.too_late + got.redundant + lost == got.replies  # each counted once
    # asked again every 2 periods within 9 periods of slack: most come back in time despite the loss
    assert 0.5 * missing < got.in_time <= missing and got.too_late == 0


def test_requests_are_heard_only_from_out_neighbours_in_their_own_name():
    pair = Pair(recovering())
    pair.publish(3)
    resent = pair.bus.subscribe(KEYS.recovered(1, 2))  # robot 1 is heard by robot 2 only

    def ask(key: str, sender: int, seqs: tuple[int, ...]) -> None:
        pair.bus.publish(key, msg.encode(msg.RecoveryRequest(Header(sender, 1, 0.0, 0.0), seqs)))

    ask(KEYS.recovery_request(1, 2), 2, (1, 2))
    assert [msg.decode(msg.Estimate, p, msg.Expect.robot(5, 1)).header.seq for _, p, _ in resent.drain()] == [1, 2]
    ask(KEYS.recovery_request(1, 3), 3, (1,))  # robot 3 is not an out-neighbour of robot 1: nobody listens
    ask(KEYS.recovery_request(1, 2), 3, (1,))  # robot 3 in robot 2's name
    ask(KEYS.recovery_request(1, 2), 1, (1,))  # robot 1 itself
    pair.bus.publish(KEYS.recovery_request(1, 2), b"\xc1 junk")
    bad = msgpack.packb({"v": 1, "k": "recover", "s": 2, "q": 1, "t": 0.0, "w": 0.0, "seqs": [True]})
    pair.bus.publish(KEYS.recovery_request(1, 2), bad)
    assert resent.drain() == []
    assert pair.recovery[1].stats().refused == 4 and pair.drops[1].counts["recover"] == 4
    assert pair.recovery[1].stats().served == 2


def test_recovery_requests_decode_or_raise_saying_what_was_expected():
    request = msg.RecoveryRequest(Header(2, 1, 0.0, 0.0), (5, 6))
    assert msg.decode(msg.RecoveryRequest, msg.encode(request), msg.Expect.robot(5, 2)) == request
    with pytest.raises(WireError, match="expected sender 4 but found 2"):  # the sender is bound to the key
        msg.decode(msg.RecoveryRequest, msg.encode(request), msg.Expect.robot(5, 4))
    body = msgpack.unpackb(msg.encode(request))
    for seqs, error in (
        ([], "expected 1 to 64 items but found 0"),
        (list(range(1, 66)), "expected 1 to 64 items but found 65"),
        ([0], "integers in 1.."),
        ([1.0], "integers in 1.."),
        ("1", "expected a list of integers but found str"),
    ):
        with pytest.raises(WireError, match=error):
            msg.decode(msg.RecoveryRequest, msgpack.packb({**body, "seqs": seqs}), msg.Expect.robot(5, 2))


def test_a_derived_base_lag_can_make_room_for_one_retransmission():
    base = {"agents__reception": "fixed_lag", "network__default": {"delay": 0.03}, "faults": []}
    plain = admit(scenario_variant(**base), "lockstep")
    assert plain.max_age == pytest.approx(DT + 0.03)  # one period + the delay: no slack for a round trip
    roomy = admit(scenario_variant(**base, agents__recovery={"enabled": True, "slack": "auto"}), "lockstep")
    # the wait (delay + one period), both legs (2 delays), one period to the tick that uses it
    assert roomy.max_age == pytest.approx(DT + 0.03 + (0.03 + DT) + 2 * 0.03 + DT)
    assert "one retransmission" in roomy.reason
    ring = admit(
        scenario_variant(**base, graph={"kind": "ring"}, agents__recovery={"enabled": True, "slack": "auto"}),
        "lockstep",
    )
    assert ring.max_age == pytest.approx(roomy.max_age + DT)  # inside the Y the answer waits for a tick
    fixed = admit(scenario_variant(**base, agents__recovery={"enabled": True, "slack": 0.1}), "lockstep")
    assert fixed.max_age == pytest.approx(DT + 0.03 + 0.1)
    off = admit(
        scenario_variant(**{**base, "agents__reception": "fixed_lag"}, agents__recovery={"slack": 0.1}), "lockstep"
    )
    assert off.max_age == plain.max_age  # recovery off: no slack


def test_recovery_settings_are_strict():
    with pytest.raises(ScenarioError, match=r"recovery\.enabled: expected reception fixed_lag"):
        scenario_variant(agents__recovery={"enabled": True})
    with pytest.raises(ScenarioError, match="histroy"):
        scenario_variant(agents__reception="fixed_lag", agents__recovery={"enabled": True, "histroy": 3})
    with pytest.raises(ScenarioError, match="max_ticks"):
        scenario_variant(agents__reception="fixed_lag", agents__recovery={"enabled": True, "max_ticks": 65})
    with pytest.raises(ScenarioError, match="slack"):
        scenario_variant(agents__reception="fixed_lag", agents__recovery={"enabled": True, "slack": "lots"})


def test_only_in_neighbours_may_ask_a_robot_again_and_only_for_themselves():
    scenario = recovering(switching=[{"arc": [3, 1], "present": [[0.5, 1.5]]}])
    acl = router_access(scenario, KEYS, Mesh(), "main")

    def allowed(robot: int, message: str, key: str) -> bool:
        return matching_rule(acl, Check(robot_user(robot), message, "ingress", key)) is not None

    for robot in range(1, 6):
        for j in range(1, 6):
            for asker in range(1, 6):  # robot asks j in its own name if j is an in-neighbour, and hears back
                mine = asker == robot and j in scenario.in_neighbours(robot)
                assert allowed(robot, "put", KEYS.recovery_request(j, asker)) == mine, (robot, j, asker)
                assert allowed(robot, "declare_subscriber", KEYS.recovered(j, asker)) == mine, (robot, j, asker)
                serving = j == robot and robot in scenario.in_neighbours(asker)  # and serves its out-neighbours
                assert allowed(robot, "declare_subscriber", KEYS.recovery_request(j, asker)) == serving
                assert allowed(robot, "put", KEYS.recovered(j, asker)) == serving
    assert allowed(1, "put", KEYS.recovery_request(3, 1))  # the switching arc 3 -> 1
    off = process_grants(scenario_variant(), KEYS)
    assert not any("/ask/" in k or "/resend/" in k for g in off.values() for k in (*g.publishes, *g.subscribes))


def ticks_outside(folder: Path, dt: float, end: float) -> int:
    """Ticks at which an observer used a Y older than the bound: the communication alarm's spans."""
    open_at: dict[tuple[int, int], float] = {}
    total = 0.0
    for record in read_alarm_log(folder / "alarms.jsonl"):
        if isinstance(record, LinkAlarmRecord) and record.source != 0:
            key = (record.observer, record.source)
            if record.raised:
                open_at[key] = record.t
            elif key in open_at:
                total += record.t - open_at.pop(key)
    total += sum(end - t for t in open_at.values())
    return round(total / dt)


def test_in_lockstep_at_30_percent_loss_recovery_brings_the_ticks_outside_the_guarantee_down(tmp_path):
    base = {
        "duration": 10.0,
        "agents__reception": "fixed_lag",
        "thresholds__max_age": 0.2,
        "thresholds__lag_window": 0.0,
        "network__default": {"delay": 0.05, "loss": 0.3},
    }
    off = simulate(scenario_variant(**base), tmp_path / "off", figures=False)
    on = simulate(scenario_variant(**base, agents__recovery={"enabled": True}), tmp_path / "on", figures=False)
    ticks = 500 * 6  # 500 ticks, 6 links
    outside_off, outside_on = (ticks_outside(tmp_path / k, DT, 10.0) for k in ("off", "on"))
    # without recovery about every lost Y puts its tick outside (0.3); with it, a lost one comes back
    # when neither leg loses it (0.7 ** 2), so about 0.3 * 0.51 of the ticks stay outside
    assert 0.2 < outside_off / ticks < 0.4, outside_off
    assert outside_on < 0.7 * outside_off, (outside_on, outside_off)
    assert off.guarantee is not None and on.guarantee is not None  # the team's figure says the same
    assert on.guarantee.violation_fraction < 0.85 * off.guarantee.violation_fraction
    assert off.recovery is None and on.recovery is not None
    got = on.recovery
    assert got.requests == got.served and got.in_time > 0.3 * got.requests
    assert got.request_bytes > 0 and got.reply_bytes > got.request_bytes
    assert on.agents["2"].recovery is not None and on.agents["2"].recovery.requests > 0


def test_on_top_of_the_lag_window_recovery_asks_only_what_the_window_misses(tmp_path):
    base = {
        "duration": 10.0,
        "agents__reception": "fixed_lag",
        "thresholds__max_age": 0.08,
        "thresholds__lag_window": 0.1,  # K = 5 periods
        "network__default": {"delay": 0.02, "loss": 0.3},
    }
    window = simulate(scenario_variant(**base), tmp_path / "window", figures=False)
    both = simulate(scenario_variant(**base, agents__recovery={"enabled": True}), tmp_path / "both", figures=False)
    lost = sum(link.dropped_loss or 0 for link in both.network.links.values())
    assert both.recovery is not None and 0 < both.recovery.asked < 0.1 * lost  # runs of losses the window misses
    assert window.guarantee is not None and both.guarantee is not None
    assert both.guarantee.violation_fraction < 0.5 * window.guarantee.violation_fraction


def test_without_loss_recovery_asks_nothing_and_changes_nothing(tmp_path):
    base = {"duration": 4.0, "agents__reception": "fixed_lag", "thresholds__max_age": 0.2, "faults": []}
    off = simulate(scenario_variant(**base), tmp_path / "off", figures=False)
    on = simulate(scenario_variant(**base, agents__recovery={"enabled": True}), tmp_path / "on", figures=False)
    assert on.recovery is not None and on.recovery.requests == 0
    assert (tmp_path / "on" / "alarms.jsonl").read_bytes() == (tmp_path / "off" / "alarms.jsonl").read_bytes()
    assert on.model_copy(update={"recovery": None, "agents": off.agents}) == off


# --- on arcs both ways (an undirected ring): requests and answers ride the Y -------------------------


class Ring:
    """Five robots on an undirected ring, each with its reception and recovery, ticking as the agent
    node does: drain (every Y of the previous tick, encoded and decoded, but those in ``lose``), use,
    then publish a Y carrying this tick's requests and answers."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.now = 0.0
        self.bus = MemoryBus(clock=lambda: self.now)  # one-way arcs: answers stamped at the tick
        age = admit(scenario, "lockstep")
        self.robots = range(1, 6)
        self.receptions = {r: Reception(scenario, r, age) for r in self.robots}
        self.drops = {r: DropCounter() for r in self.robots}
        self.recovery = {
            r: Recovery(self.bus, scenario, KEYS, r, self.receptions[r], self.drops[r], "lockstep") for r in self.robots
        }
        self.outbox: dict[int, msg.Estimate] = {}
        for r in self.robots:
            for j in self.receptions[r].neighbours:
                self.receptions[r].links[j].hold(y_of(j, 0), counted=False)
        self.carried: list[msg.Estimate] = []  # every Y that carried something

    def tick(
        self, n: int, lose: set[tuple[int, int, int]] = frozenset(), forge: dict | None = None, check=None
    ) -> None:
        """Tick n; ``lose``: (sender, receiver, seq) not delivered; ``forge``: sender -> a function that
        rewrites its carrier before it goes out; ``check(robot, t)`` called before each carrier is made."""
        now = self.now = n * DT
        for r in self.robots:
            reception = self.receptions[r]
            for j in reception.neighbours:
                sent = self.outbox.get(j)
                if sent is not None and (j, r, sent.header.seq) not in lose:
                    wire = msg.decode(msg.Estimate, msg.encode(sent), msg.Expect.robot(5, j))
                    reception.receive_estimate(j, wire, sent.header.t)  # received as sent, as in lockstep
                released = reception.release(j, now)
                self.recovery[r].collect(j, now, 0.0, released)
            reception.inputs(now, None)
        for r in self.robots:
            if check is not None:
                check(r, now)
            plain = y_of(r, n + 1)
            asks, resends = self.recovery[r].carry(now)
            carrier = msg.Estimate(plain.header, plain.y, asks, resends)
            if forge and r in forge:
                carrier = forge[r](carrier)
            if asks or resends:
                self.carried.append(carrier)
            self.outbox[r] = carrier
            self.recovery[r].published(carrier)
            self.recovery[r].ask(now, now)


@pytest.mark.parametrize(
    ("graph", "delay"), [("ring", 0.0), ("ring", 0.03), ("paper", 0.03)]
)  # 0: a derived wait of 0 inside the Y (lockstep); the paper's graph: every arc one way, on the keys
def test_the_cheap_check_never_hides_a_y_the_full_rule_would_ask_for(graph, delay):
    ring = {"graph": {"kind": "ring"}} if graph == "ring" else {}
    team = Ring(scenario_variant(**RECOVERING, **ring, network__default={"delay": delay}))
    rng = np.random.default_rng(7)
    counts = {"checked": 0, "skipped": 0}

    def check(robot: int, t: float) -> None:  # what the tick's check says, against the rule on a copy
        rec = team.recovery[robot]
        again, scan, deferred, first = dict(rec._again), dict(rec._scan), rec._deferred, rec._again_first
        wanted = team.receptions[robot].wanted(t)
        full = plan_requests(wanted, t, rec.waits, rec.trips, dict(rec.asked), 4, 8, DT, 0, None, rec.retry)
        if not rec.due(t):
            assert full == [], (t, robot)
            counts["skipped"] += 1
        counts["checked"] += 1
        rec._again, rec._scan, rec._deferred, rec._again_first = again, scan, deferred, first  # the tick checks again

    for n in range(300):
        lose = {(j, i, n) for j in team.robots for i in team.robots if rng.random() < 0.1}
        team.tick(n, lose=lose, check=check)
    got = team.recovery[2].stats()
    assert got.in_time > 20 and got.redundant < 0.1 * got.replies
    assert 0.3 * counts["checked"] < counts["skipped"] < counts["checked"], counts  # it did skip


def ring() -> Scenario:
    return scenario_variant(**RECOVERING, graph={"kind": "ring"})


def test_on_a_ring_a_lost_y_comes_back_inside_the_y_with_no_message_of_its_own():
    team = Ring(ring())
    asks = team.bus.subscribe(KEYS.recovery_request(1, 2))
    for n in range(20):
        team.tick(n, lose={(1, 2, 3)})  # Y_1^3 (robot 1's tick 2) never reaches robot 2
    got, served = team.recovery[2].stats(), team.recovery[1].stats()
    # robot 2 asked inside its Y_2^4 of tick 3 (Y_1^3 overdue after one period), robot 1 read it at its
    # tick 4 and sent Y_1^3 again inside its Y_1^5, which robot 2 held at tick 5, well before tick 11
    request = next(c for c in team.carried if c.header.sender == 2)
    assert request.asks == ((1, (3,)),) and request.header.seq == 4
    answer = next(c for c in team.carried if c.header.sender == 1)
    assert answer.header.seq == 5 and [(k, e.header.seq) for k, e in answer.resends] == [(2, 3)]
    assert np.array_equal(answer.resends[0][1].y, y_of(1, 3).y)  # the very Y_1^3, through the wire
    assert (got.requests, got.asked, got.replies, got.in_time, got.too_late, got.implausible) == (1, 1, 1, 1, 0, 0)
    assert team.receptions[2].links[1].recovered == 1
    assert served.served == 1 and served.served_bytes == got.reply_bytes > 16 * 5
    assert asks.drain() == [] and not team.recovery[2].links  # no ask/resend keys on a ring
    assert all(c.header.sender in (1, 2) for c in team.carried)  # nobody else asked or answered
    assert team.recovery[3].stats().replies == 0  # robot 3 hears Y_2's request for robot 1 but it is not its


def test_a_lost_carrier_loses_its_request_and_the_request_is_made_again():
    team = Ring(ring())
    for n in range(20):
        team.tick(n, lose={(1, 2, 3), (2, 1, 4)})  # Y_1^3 lost, and so is Y_2^4, which asked for it
    got = team.recovery[2].stats()
    assert got.requests == 2 and got.in_time == 1  # asked again after twice the wait, recovered in time
    assert [c.asks for c in team.carried if c.header.sender == 2] == [((1, (3,)),), ((1, (3,)),)]


def forged(make: object) -> object:
    """Robot 1's carrier with one more answer for robot 2, made by ``make(carrier)``."""

    def rewrite(carrier: msg.Estimate) -> msg.Estimate:
        if carrier.header.seq != 8:
            return carrier
        return msg.Estimate(carrier.header, carrier.y, carrier.asks, (*carrier.resends, (2, make(carrier))))

    return rewrite


@pytest.mark.parametrize(
    ("case", "make", "problem"),
    [
        ("from the future", lambda c: y_of(1, 12), "older than the carrier"),
        ("the carrier itself", lambda c: y_of(1, 8), "older than the carrier"),
        ("off the grid", lambda c: msg.Estimate(Header(1, 5, 5 * DT, 0.0), y_of(1, 5).y), "the tick of seq 5"),
        ("past the cache", lambda c: y_of(1, 7), None),  # a history of 4 (below): 7 is within, 3 is not
    ],
)
def test_an_impossible_embedded_answer_is_dropped_and_counted(case, make, problem):
    base = {**RECOVERING, "agents__recovery": {"enabled": True, "history": 4}}
    team = Ring(scenario_variant(**base, graph={"kind": "ring"}))
    for n in range(12):
        # robot 2 misses Y_1^6 and Y_1^7 (ticks 5, 6); robot 1's Y_1^8 also carries what ``make`` forges
        team.tick(n, lose={(1, 2, 6), (1, 2, 7)}, forge={1: forged(make)})
    got = team.recovery[2].stats()
    if problem is None:  # the control: a possible answer is taken (a duplicate of a genuine one here)
        assert got.implausible == 0 and got.in_time == 2
        return
    assert got.implausible == 1, case
    assert team.drops[2].counts["recover"] == 1 and problem in team.drops[2].last_reason["recover"]
    assert got.in_time == 2  # the genuine answers were still taken
    held_or_used = {e.header.seq for e in team.receptions[2].links[1].held} | {team.receptions[2].links[1].used_seq()}
    assert 12 not in held_or_used or case != "from the future"


def test_an_embedded_answer_older_than_the_senders_cache_or_of_another_sender_is_dropped():
    carrier = Header(1, 10, 9 * DT, 9 * DT)
    assert embedded_problem(carrier, Header(1, 6, 5 * DT, 5 * DT), DT, 4) is None
    # on the wire an answer has no sender of its own (the carrier's); handed over (lockstep) it is checked
    assert "expected sender 1" in str(embedded_problem(carrier, Header(3, 6, 5 * DT, 5 * DT), DT, 4))
    assert "expected seq in 6..9" in str(embedded_problem(carrier, Header(1, 5, 4 * DT, 4 * DT), DT, 4))
    assert "before the carrier" in str(embedded_problem(carrier, Header(1, 6, 5 * DT, 10.0), DT, 4))  # wall


def test_on_a_ring_no_robot_is_granted_the_ask_or_resend_keys_and_one_way_arcs_keep_them():
    grants = process_grants(ring(), KEYS)
    for robot in range(1, 6):
        keys = {*grants[robot_user(robot)].publishes, *grants[robot_user(robot)].subscribes}
        assert not [k for k in keys if "/ask/" in k or "/resend/" in k], robot
    paper = process_grants(recovering(), KEYS)  # arcs 1->2, 2->3, 3->4, 4->5, 5->1, 4->2: all one way
    assert KEYS.recovery_request(1, 2) in paper[robot_user(2)].publishes
    assert KEYS.recovery_request(1, 3) not in paper[robot_user(3)].publishes  # 3 does not hear 1


@pytest.mark.parametrize("count", [5, 25, 100])
def test_the_bytes_counted_for_an_entry_are_those_msgpack_writes(count):
    answer = msg.Estimate(Header(1, 70_000, 1.0, 2.0), np.zeros((count, 2)))
    for who, seqs in ((2, (3,)), (200, tuple(range(120, 140))), (300, (70_000, 2**33))):
        assert msg.carried_bytes((who, seqs)) == len(msgpack.packb([who, list(seqs)]))
        entry = [who, 70_000, 1.0, 2.0, answer.y.tobytes()]
        assert msg.carried_bytes((who, answer)) == len(msgpack.packb(entry))


def test_estimates_carrying_requests_and_answers_decode_or_raise_saying_what_was_expected():
    carrier = msg.Estimate(Header(1, 9, 8 * DT, 8 * DT), y_of(1, 9).y, ((2, (6, 7)),), ((2, y_of(1, 6)),))
    back = msg.decode(msg.Estimate, msg.encode(carrier), msg.Expect.robot(5, 1))
    assert back.asks == carrier.asks and back.resends[0][1].header == y_of(1, 6).header
    assert msg.encode(y_of(1, 9)) == msg.encode(carrier.plain())  # a Y that carries nothing: as before
    body = msgpack.unpackb(msg.encode(carrier))
    for field, value, error in (
        ("a", [[9, [1]]], "expected a robot in 1..5"),
        ("a", [[2, []]], "expected 1 to 64 items"),
        ("a", [[2, [1], 3]], r"expected \[robot, \[seq, ...\]\]"),
        ("a", [[2, [1]]] * 65, "at most 64 entries"),
        ("r", [[2, 0, 0.0, 0.0, b""]], "expected a sequence number"),
        ("r", [[2, 3, 1, 0.0, b""]], "finite float times"),
        ("r", [[2, 3, 0.04, 0.0, b"\0" * 8]], "expected 80 bytes"),
        ("r", {"2": 1}, "expected a list of at most 64 entries but found dict"),
    ):
        with pytest.raises(WireError, match=error):
            msg.decode(msg.Estimate, msgpack.packb({**body, field: value}), msg.Expect.robot(5, 1))
