"""Accommodation after isolation (issue 23): the team decision, exclusion, compensation, on the lockstep runner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import scenario_variant
from zenfdi.agents.accommodation import compensation as comp
from zenfdi.agents.accommodation.decision import DecisionParams, VoteBook, decide, merge, switch_ticks, write_own_row
from zenfdi.agents.accommodation.reduced import UNWATCHED, reduced_block, reduced_scenario, surviving_exclusions
from zenfdi.agents.accommodation.slots import assign
from zenfdi.agents.accommodation.team import Accommodator
from zenfdi.agents.tasks import TaskReference
from zenfdi.agents.thresholds.age import admit
from zenfdi.agents.thresholds.tables import threshold_table
from zenfdi.errors import ScenarioError
from zenfdi.orchestrator.lockstep.runner import simulate


def variant(**overrides):
    return scenario_variant("accommodation", **overrides)


def result(out):
    return json.loads((out / "accommodation.json").read_text())


# --- the scenario ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ({"mode": "drop"}, "accommodation.mode: expected 'none', 'exclude', 'compensate' or 'both' but found 'drop'"),
        ({"mode": "both", "quorum": 5}, "accommodation.quorum: expected at most the 4 observers other than the target"),
        ({"mode": "both", "holds": 1.0}, "accommodation.holds"),
        ({"mode": "both", "hold": -1.0}, "accommodation.hold"),
    ],
)
def test_bad_accommodation_is_a_one_line_error(value, message):
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(".", r"\.")):
        variant(accommodation=value)


def test_mode_alone_is_short_for_the_mapping():
    assert variant(accommodation="exclude").accommodation.mode == "exclude"


def test_the_papers_directed_graph_survives_no_exclusion_and_its_undirected_version_every_one():
    assert surviving_exclusions(scenario_variant("paper-simulation")) == []
    assert surviving_exclusions(variant()) == [1, 2, 3, 4, 5]


# --- the decision ---------------------------------------------------------------------------------


def params(**changes):
    base = {"count": 5, "quorum": None, "hold": 50, "commit": 25, "grace": 0, "vote_every": 5, "excludes": True}
    return DecisionParams(**{**base, **changes})


def flagged_book(origins, target, since, stamp):
    book = VoteBook.empty(5)
    for v in origins:
        active = np.zeros(5, bool)
        active[target] = True
        book = write_own_row(book, v, np.zeros(5, bool), since - 1, -1)
        book = write_own_row(book, v, active, since, -1)
        book = write_own_row(book, v, active, stamp, -1)
    return book


def test_a_quorum_sets_one_switch_tick_for_every_agent_that_holds_the_rows():
    book = flagged_book([0, 1, 3], target=2, since=100, stamp=200)
    everyone = np.ones(5, bool)
    due = switch_ticks(book, params(), everyone)
    assert due[2] == 100 + 50 + 25  # the 3rd of 4 voters (majority) completed its hold at 150
    assert (np.delete(due, 2) == -1).all()
    # a fourth vote arriving later does not move it: the q-th smallest completion is unchanged
    later = flagged_book([4], target=2, since=180, stamp=260)
    merged = merge(book, later, receiver=0, ignored=np.zeros(5, bool))
    assert switch_ticks(merged, params(), everyone)[2] == 175


def test_forged_rows_cannot_make_an_agent_exclude_a_robot_its_own_observer_does_not_flag():
    """A liar relays rows that make every other observer flag healthy robot 3 (index 2) since tick 0."""
    forged = flagged_book([0, 1, 3, 4], target=2, since=0, stamp=10_000)
    honest = merge(VoteBook.empty(5), forged, receiver=1, ignored=np.zeros(5, bool))
    everyone = np.ones(5, bool)
    assert switch_ticks(honest, params(), everyone)[2] >= 0  # the forged quorum is there...
    quiet = np.zeros(5, bool)  # ...but observer 2's own alarm on robot 3 is down
    assert not decide(honest, params(), everyone, quiet, 20_000).any()


def test_a_row_about_the_receiver_itself_is_never_taken_from_someone_else():
    forged = flagged_book([1], target=2, since=0, stamp=10_000)
    mine = flagged_book([1], target=4, since=5, stamp=6)
    merged = merge(mine, forged, receiver=1, ignored=np.zeros(5, bool))
    assert merged.since[1, 2] == -1 and merged.since[1, 4] == 5


# --- slots ------------------------------------------------------------------------------------------


def crossing(a, b, c, d) -> bool:
    def side(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def test_reassigned_slots_never_cross_paths():
    rng = np.random.default_rng(23)
    for _ in range(200):
        size = int(rng.integers(2, 7))
        old, new = rng.normal(size=(size, 2)), rng.normal(size=(size, 2))
        to = assign(old, new)
        for i in range(size):
            for j in range(i + 1, size):
                assert not crossing(old[i], new[to[i]], old[j], new[to[j]])


def test_a_line_keeps_its_order_and_spacing_without_the_excluded_robot(tmp_path):
    out = tmp_path / "run"
    simulate(
        variant(duration=40.0, accommodation="exclude", faults=[{"robot": 2, "kind": "stop", "start": 10.0}]),
        out,
        figures=False,
    )
    with np.load(out / "accommodation.npz") as data:
        desired, members = data["desired"][-1], data["members"][-1]
    assert members.tolist() == [True, False, True, True, True]
    ys = desired[members][:, 1]
    assert np.all(np.diff(ys) > 0)  # robots 1, 3, 4, 5 keep their order along the line
    assert np.allclose(np.diff(ys), 0.4)  # and the line's spacing


# --- compensation ---------------------------------------------------------------------------------


def test_the_estimator_converges_to_a_constant_fault_within_its_stated_bound():
    scenario = variant()
    p = comp.EstimatorParams.from_scenario(scenario)
    rng = np.random.default_rng(0)
    phi, nu, eta = np.array([0.3, -0.2]), 0.05, 0.05
    y, state = np.zeros(2), comp.start(comp.EstimatorState.idle(p.window), np.zeros(2), 0)
    worst = 0.0
    for n in range(1, 2000):
        w = rng.uniform(-1, 1, 2) * eta / np.sqrt(2)
        y = y + p.dt * (phi + w)
        noise = rng.uniform(-1, 1, 2) * nu / np.sqrt(2)
        state = comp.step(state, p, y + noise, n)
        if n * p.dt > 10.0:
            worst = max(worst, float(np.linalg.norm(state.phi - phi)))
    assert state.frozen > 0 and state.gave_up < 0
    assert worst <= p.error_bound(nu, eta)


def test_a_stop_is_not_taken_for_a_compensated_fault():
    """The command has no effect: y drifts by minus the command held, which the estimate chases to its limit."""
    p = comp.EstimatorParams.from_scenario(variant())
    state = comp.start(comp.EstimatorState.idle(p.window), np.zeros(2), 0)
    y = np.zeros(2)
    for n in range(1, 1500):
        u = comp.command(np.array([0.1, 0.0]), state)
        y = y - p.dt * u
        state = comp.step(state, p, y, n)
    assert state.frozen < 0 and state.gave_up > 0


# --- reduced thresholds ---------------------------------------------------------------------------


def test_reduced_thresholds_equal_a_team_of_n_minus_1_from_the_start_once_the_switch_term_decays():
    scenario = variant(accommodation="exclude")
    age = admit(scenario, "lockstep")
    members = np.array([True, False, True, True, True])
    switch, total = 50, scenario.ticks + 1
    block = reduced_block(scenario, members, 3.0, switch, total, age)
    from_start = reduced_scenario(scenario, members, 0.6, total)  # another initial bound, from t = 0
    # the table stops where its terms have decayed (its last row holds for every later tick): compare up to there
    direct = threshold_table(from_start, range(4), age, None).values
    kept = np.flatnonzero(members)
    span = min(len(block), len(direct))
    gap = np.array([np.abs(block[n][np.ix_(kept, kept)] - direct[n]).max() for n in range(span)])
    assert gap[0] > 0.1  # the larger bound at the switch is felt first...
    assert np.all(np.diff(gap[::50]) <= 1e-12)  # ...then its term decays...
    # ...to the thresholds of a team of N - 1 from the start (46 s on, the slowest mode leaves 1e-3 of them)
    assert gap[-1] < 1e-5 * gap[0] and gap[-1] < 1e-3 * direct[-1].min()
    assert (block[:, 1, :] == UNWATCHED).all() and (block[:, :, 1] == UNWATCHED).all()


def test_the_switch_starts_from_the_bound_that_held_before_it():
    scenario = variant(accommodation="exclude")
    age = admit(scenario, "lockstep")
    from zenfdi.agents.thresholds.tables import thresholds_for

    table = thresholds_for(scenario, range(5), age).values
    acc = Accommodator.create(scenario, range(5), table, age, TaskReference.compile(scenario.task, 5))
    before = acc.views[0].bound
    leaving = np.array([False, True, False, False, False])
    acc._switch(0, leaving, 1500, 30.0)
    after = acc.views[0].bound
    assert after.y0 == pytest.approx(before.at(30.0, ~leaving))
    assert after.y0 < before.y0  # the bound had decayed since t = 0


# --- the lockstep runner ------------------------------------------------------------------------------


def test_exclusion_removes_both_faulty_robots_and_the_formation_recovers(tmp_path):
    simulate(variant(accommodation="exclude"), tmp_path, figures=False)
    r = result(tmp_path)
    assert [e["robot"] for e in r["excluded"]] == [3, 2]
    assert all(e["rightly"] for e in r["excluded"]) and r["excluded_wrongly"] == []
    assert all(e["recovery"] is not None and e["recovery"] <= 10.0 for e in r["excluded"])
    assert r["false_alarms_after_switch"] == []
    assert r["final_formation_error"] < 2 * r["fault_free_level"]


def test_both_compensates_the_additive_fault_excludes_the_stop_and_still_detects_a_second_fault(tmp_path):
    second = {"robot": 3, "kind": "additive", "vector": [-0.3, 0.2], "start": 50.0}
    faults = [*read_faults(), second]
    summary = simulate(variant(accommodation="both", faults=faults), tmp_path, figures=False)
    r = result(tmp_path)
    (compensated,) = [c for c in r["compensated"] if c["robot"] == 3]
    assert compensated["settled"] is not None and compensated["settled"] < 50.0
    assert np.allclose(compensated["phi_hat"], [0.3, 0.3], atol=0.03)
    assert [e["robot"] for e in r["excluded"]][:1] == [2] and r["excluded_wrongly"] == []
    assert r["excluded"][0]["recovery"] <= 10.0
    assert summary.faults[2].detected_by_any  # the second fault of the compensated robot
    assert r["false_alarms_after_switch"] == []


def read_faults():
    return [f.model_dump(mode="json") for f in variant().faults]


def test_accommodation_none_writes_the_scores_but_changes_nothing(tmp_path):
    a, b = tmp_path / "named", tmp_path / "unnamed"
    simulate(variant(accommodation="none", duration=25.0), a, figures=False)
    plain = scenario_variant("accommodation", duration=25.0)
    data = plain.model_dump(mode="json", by_alias=True, exclude={"accommodation"})
    from zenfdi.scenario import Scenario

    simulate(Scenario.model_validate(data), b, figures=False)
    for name in ("plant.npz", "observer-3.npz"):
        with np.load(a / "traces" / name) as x, np.load(b / "traces" / name) as y:
            for key in x.files:
                assert np.array_equal(x[key], y[key])
    assert (a / "accommodation.json").exists() and not (b / "accommodation.json").exists()


# --- a healthy robot is never excluded ------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_no_healthy_robot_is_excluded_under_the_papers_noise(tmp_path, seed):
    simulate(variant(accommodation="both", faults=[], duration=30.0, seed=seed), tmp_path, figures=False)
    r = result(tmp_path)
    assert r["excluded"] == [] and r["compensated"] == []


@pytest.mark.parametrize("seed", range(3))
def test_no_healthy_robot_is_excluded_under_10_percent_loss(tmp_path, seed):
    scenario = variant(accommodation="exclude", seed=seed, network__default__loss=0.1)
    simulate(scenario, tmp_path, figures=False)
    r = result(tmp_path)
    assert sorted(e["robot"] for e in r["excluded"]) == [2, 3] and r["excluded_wrongly"] == []


def test_a_lying_robot_cannot_get_a_healthy_robot_excluded(tmp_path, monkeypatch):
    """Robot 5 claims, under its own name and forging everyone else's rows, that robot 1 has been
    flagged since t = 0; the team excludes the faulty robots and never robot 1."""
    honest = Accommodator.outgoing

    def lying(self, row, tick):
        book = honest(self, row, tick)
        if row != 4:
            return book
        since = book.since.copy()
        since[:, 0] = 0
        return VoteBook(
            stamp=np.full(5, tick + 10_000), since=since, compensated=book.compensated, gave_up=book.gave_up
        )

    monkeypatch.setattr(Accommodator, "outgoing", lying)
    simulate(variant(accommodation="exclude"), tmp_path, figures=False)
    r = result(tmp_path)
    assert 1 not in [e["robot"] for e in r["excluded"]] and r["excluded_wrongly"] == []


def test_an_exclusion_that_would_cut_the_graph_halts_the_team_instead(tmp_path, caplog):
    """The paper's directed graph survives no exclusion: the team says so and stands still."""
    scenario = scenario_variant("paper-simulation", accommodation="exclude", duration=30.0)
    with caplog.at_level("WARNING"):
        simulate(scenario, tmp_path, figures=False)
    r = result(tmp_path)
    assert r["excluded"] == []
    halted = {observer for observer, robot in r["halted"] if robot == 3}
    assert halted >= {1, 2, 4, 5}
    assert any("not strongly connected" in m for m in caplog.messages)
    first = min(e["t"] for e in r["events"] if e["kind"] == "halt")
    with np.load(tmp_path / "accommodation.npz") as data:
        t, points = data["t"], data["points"]
    later = t > first + 0.1
    moved = np.linalg.norm(points[later][-1] - points[later][0], axis=1)
    assert (
        moved[[0, 1, 3, 4]].max() < 0.02
    )  # the healthy robots stand still (noise only); robot 3 drifts with its fault


def test_a_faulty_robot_that_denies_its_flags_and_claims_to_compensate_is_still_excluded(tmp_path, monkeypatch):
    """Robot 2 (stopped at 30 s) says it flags nothing and has compensated since t = 0: the claim buys
    it the inflated thresholds on its column, and no grace; the others still exclude it."""
    honest = Accommodator.outgoing

    def lying(self, row, tick):
        book = honest(self, row, tick)
        if row != 1:
            return book
        since, compensated = book.since.copy(), book.compensated.copy()
        since[1], compensated[1] = -1, 0
        return VoteBook(stamp=book.stamp, since=since, compensated=compensated, gave_up=book.gave_up)

    monkeypatch.setattr(Accommodator, "outgoing", lying)
    simulate(variant(accommodation="exclude"), tmp_path, figures=False)
    r = result(tmp_path)
    assert [e["robot"] for e in r["excluded"]] == [3, 2] and r["excluded_wrongly"] == []
