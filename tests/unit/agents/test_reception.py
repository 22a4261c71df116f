"""The playout buffer of agents/reception.py against the orders, copies and forgeries a link or a lying
sender can produce: under fixed-lag reception the Y_j used at tick n must be exactly Y_j^(n - D)
whenever it arrived in time, whatever overtook it; a duplicate is never used twice; a header that
its sender cannot have sent moves nothing; the recovery hook names exactly what is missing."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import scenario_variant
from zenfdi.agents.reception import Reception
from zenfdi.agents.thresholds.age import admit
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header

DT = 0.02


def fixed_lag(max_age: float = 0.12, **overrides: object) -> Reception:
    scenario = scenario_variant(agents__reception="fixed_lag", thresholds__max_age=max_age, faults=[], **overrides)
    return Reception(scenario, 2, admit(scenario, "lockstep"))  # robot 2 hears robots 1 and 4


def estimate(sender: int, seq: int) -> msg.Estimate:
    """Y_sender^seq, carrying its own index so that the test can read which one was used."""
    return msg.Estimate(Header(sender, seq, (seq - 1) * DT, 0.0), np.full((5, 2), float(seq)))


def deliver(reception: Reception, sender: int, seq: int, at: float) -> None:
    """Hand a Y straight to the buffer at run time ``at`` (no link model: the test is the link)."""
    e = estimate(sender, seq)
    assert reception.plausible(e.header, at)
    reception.links[sender].hold(e, counted=True)


def used_indices(reception: Reception, tick: int) -> dict[int, int]:
    heard, _ = reception.inputs(tick * DT, None)
    return {j: int(y[0, 0]) for j, y in zip(reception.links, heard, strict=True)}


@pytest.mark.parametrize("seed", range(5))
def test_fixed_lag_plays_out_every_y_at_its_lag_whatever_order_it_arrives_in(seed):
    # every Y arrives within the slack, in a random order with copies (jitter up to D periods,
    # reordering, duplication): every tick must use Y^(n - D) exactly, and only copies count as stale
    rng = np.random.default_rng(seed)
    reception = fixed_lag()
    lags = reception.base
    assert lags == 5
    for j in reception.links:
        deliver(reception, j, 0, -DT)
    arrivals: list[tuple[float, int, int]] = []
    ticks = 400
    for seq in range(1, ticks):
        for j in reception.links:
            sent = (seq - 1) * DT
            for _copy in range(1 + int(rng.random() < 0.2)):
                arrivals.append((sent + rng.uniform(0.0, lags * DT), j, seq))
    arrivals.sort()
    copies = len(arrivals) - 2 * (ticks - 1)
    cursor = 0
    for n in range(ticks):
        while cursor < len(arrivals) and arrivals[cursor][0] <= n * DT:
            _, j, seq = arrivals[cursor]
            deliver(reception, j, seq, n * DT)
            cursor += 1
        assert used_indices(reception, n) == dict.fromkeys(reception.links, max(n - lags, 0))
    assert sum(link.stale for link in reception.links.values()) <= copies
    assert reception.violations == []


def test_an_overtaken_y_is_played_out_not_dropped():
    # the defect of issue 19: Y^3 overtaken by Y^4 used to be dropped, and its tick used Y^2
    reception = fixed_lag(0.06)  # D = 2
    for j in reception.links:
        deliver(reception, j, 0, -DT)
    for n in range(8):
        for j in reception.links:
            for seq in {2: [1], 3: [2, 4], 4: [3, 5], 5: [6], 6: [7], 7: [8]}.get(n, []):
                deliver(reception, j, seq, n * DT)
        assert used_indices(reception, n) == dict.fromkeys(reception.links, max(n - 2, 0)), n
    assert all(link.stale == 0 for link in reception.links.values())


def test_a_duplicate_or_a_replay_is_stale_and_never_used_twice():
    reception = fixed_lag(0.06)
    link = reception.links[1]
    assert link.hold(estimate(1, 0), counted=False)
    assert link.hold(estimate(1, 1), counted=True)
    assert not link.hold(estimate(1, 1), counted=True)  # a copy of a held one
    reception.inputs(3 * DT, None)  # plays out Y^1
    assert link.used is not None and link.used.header.seq == 1
    assert not link.hold(estimate(1, 1), counted=True) and not link.hold(estimate(1, 0), counted=True)  # replays
    assert link.stale == 3


def test_sequence_number_poisoning_moves_nothing():
    # issue 20, item 2: a genuine Y_1 re-sent with sequence number 2^64 - 1 and t = -0.02 made robot 2
    # reject every later genuine Y_1. Forged headers off the sender's tick grid, or ahead of the run
    # clock, must be dropped and counted, and every genuine Y after them played out as before.
    scenario = scenario_variant(agents__reception="fixed_lag", thresholds__max_age=0.06, faults=[])
    reception = Reception(scenario, 2, admit(scenario, "lockstep"))
    genuine = estimate(1, 3)
    forged = [
        msg.Estimate(Header(1, 2**64 - 1, -DT, 0.0), genuine.y),  # the attack of issue 20
        msg.Estimate(Header(1, 2**63, (2**63 - 1) * DT, 0.0), genuine.y),  # on the grid, far ahead of the clock
        msg.Estimate(Header(1, 1000, 999 * DT, 0.0), genuine.y),  # on the grid, 20 s ahead
        msg.Estimate(Header(1, 7, 3 * DT, 0.0), genuine.y),  # off the grid
        msg.Estimate(Header(1, 0, 0.5, 0.0), genuine.y),  # an initial estimate stamped in the run
    ]
    for j in reception.links:
        reception.receive_estimate(j, estimate(j, 0), 0.0)
    for n in range(60):
        if n == 10:
            for f in forged:
                reception.receive_estimate(1, f, n * DT)
        for j in reception.links:
            reception.receive_estimate(j, estimate(j, n), n * DT)  # Y^n, published at tick n - 1
            reception.release(j, n * DT)
        assert used_indices(reception, n) == dict.fromkeys(reception.links, max(n - 2, 0)), n
    link = reception.links[1]
    assert link.implausible == len(forged) and link.stale == 0 and link.overflow == 0
    assert reception.link_stats(1).implausible == len(forged)


def test_a_flood_of_plausible_future_y_cannot_evict_what_is_due():
    reception = fixed_lag(0.06)
    link = reception.links[1]
    link.hold(estimate(1, 0), counted=False)
    for seq in range(1, 4):
        link.hold(estimate(1, seq), counted=True)
    for seq in range(30, 30 + 10 * link.capacity):  # the most a real sender can be ahead, many times over
        link.hold(estimate(1, seq), counted=True)
    assert len(link.held) <= link.capacity and link.overflow > 0
    assert [e.header.seq for e in list(link.held)[:4]] == [0, 1, 2, 3]


def test_the_recovery_hook_names_what_is_missing_and_takes_it_back_at_its_arrival():
    scenario = scenario_variant(
        agents__reception="fixed_lag", thresholds__max_age=0.06, thresholds__lag_window=0.04, faults=[]
    )
    reception = Reception(scenario, 2, admit(scenario, "lockstep"))
    base, window = reception.base, reception.window
    assert (base, window) == (2, 2)
    for j in reception.links:
        deliver(reception, j, 0, -DT)
    lost = {(1, 4), (1, 5), (4, 5)}
    for n in range(6):
        for j in reception.links:
            if n >= 1 and (j, n) not in lost:
                deliver(reception, j, n, n * DT)
        reception.inputs(n * DT, None)
    for j in reception.links:
        deliver(reception, j, 6, 6 * DT)  # Y^6, published at tick 5, the newest that can exist at tick 6
    wanted = {(w.sender, w.seq): w for w in reception.wanted(6 * DT)}
    assert set(wanted) == lost
    assert wanted[(1, 4)].due == pytest.approx((4 + base) * DT) and wanted[(1, 4)].last == pytest.approx(8 * DT)
    assert reception.receive_recovered(1, estimate(1, 4), 6.5 * DT)
    assert not reception.receive_recovered(1, estimate(1, 4), 6.6 * DT)  # a second copy
    assert used_indices(reception, 7) == {1: 4, 4: 4}  # Y^5 still missing on both: lag 3, within D + K = 4
    assert reception.links[1].recovered == 1 and reception.violations == []
    assert {(w.sender, w.seq) for w in reception.wanted(7 * DT)} == {(1, 5), (4, 5), (1, 7), (4, 7)}
    assert (1, 5) not in {(w.sender, w.seq) for w in reception.wanted(10 * DT)}  # past its last usable tick


@pytest.mark.parametrize(
    "network",
    [
        {"jitter": {"kind": "uniform", "scale": 0.1}},  # the command of issue 19
        {"delay": 0.05, "reorder": 0.3},
        {"jitter": {"kind": "uniform", "scale": 0.06}, "duplicate": 0.2, "reorder": 0.2, "reorder_delay": 0.04},
    ],
    ids=["jitter", "reorder", "jitter-duplicate-reorder"],
)
def test_the_paper_run_under_jitter_reordering_and_duplication_uses_every_y_at_its_lag(tmp_path, network):
    # issue 19: under jitter 7 288 of 17 979 delivered Y were counted stale, ages reached 0.20 s for a
    # derived max_age of 0.12 s, and 4 965 communication alarms were raised. Every delay here is within
    # the derived bound: no Y may be stale but the copies, every age at use must be the base lag exactly
    from zenfdi.orchestrator.lockstep.runner import simulate

    overrides = {f"network__default__{key}": value for key, value in network.items()}
    scenario = scenario_variant(agents__reception="fixed_lag", thresholds__lag_window=0.0, **overrides)
    summary = simulate(scenario, tmp_path, figures=False)
    assert summary.age_bound is not None and summary.age_bound.proven
    assert summary.link_alarms == [] and summary.false_alarms == []
    assert summary.guarantee is not None and summary.guarantee.outside_ticks == 0
    links = [link for agent in summary.agents.values() for link in agent.links.values()]
    assert sum(link.stale for link in links) <= sum(link.duplicated for link in links)
    lag = summary.age_bound.max_age
    assert all(
        link.age_s.max == pytest.approx(lag) and link.age_s.p50 == pytest.approx(lag, rel=2e-3) for link in links
    )
    assert all(fault.detected_by_all for fault in summary.faults)


@pytest.mark.parametrize("reception", ["newest", "fixed_lag"])
def test_a_robot_poisoning_its_own_sequence_numbers_changes_nothing_at_its_receivers(tmp_path, monkeypatch, reception):
    # issue 20, item 2, through the agents' own decode path (the reference runner: real agent nodes on a
    # memory bus): robot 1 re-sends its Y with sequence number 2^64 - 1 and t = -0.02 (which made robot
    # 2 reject every later genuine Y_1: 17 false alarms in a fault-free run), and with sequence numbers
    # on its tick grid but far ahead of the run clock. Robot 2 must go on using robot 1's genuine Y.
    from tests.support import reference
    from zenfdi.bus.memory import MemoryBus
    from zenfdi.wire.codec import Header
    from zenfdi.wire.keys import Keys

    buses = []

    def capture(*args, **kwargs):
        bus = MemoryBus(*args, **kwargs)
        buses.append(bus)
        return bus

    monkeypatch.setattr(reference, "MemoryBus", capture)
    scenario = scenario_variant(duration=8.0, faults=[], agents__reception=reception, thresholds__lag_window=0.0)
    keys = Keys("lockstep")

    def forge(n: int, outputs: list) -> None:
        if n % 50 == 10:
            y = outputs[0].y[0]
            for seq, t in [(2**64 - 1, -0.02), (n + 10_000, (n + 9_999) * DT), (2**62, (2**62 - 1) * DT)]:
                buses[0].publish(keys.y(1), msg.encode(msg.Estimate(Header(1, seq, t, n * DT), y)))

    summary = reference.simulate_with_nodes(scenario, tmp_path, figures=False, on_tick=forge)
    assert summary.false_alarms == [] and summary.link_alarms == []
    link = summary.agents["2"].links["1"]
    assert link.implausible == 3 * 8  # every forgery dropped and counted, by cause
    assert link.stale == 0 and link.age_s.max == pytest.approx(summary.age_bound.max_age)
