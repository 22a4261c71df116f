"""The accommodation scorer both runners share (orchestrator/analysis/accommodation.py): the team rebuilt
from the events the agents report, the events over the wire, the plant's positions at the ticks, and
the campaign report's reading of an exclusion too close to the end of the run to be seen recovering."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tests.conftest import CONFIGS
from zenfdi.agents.tasks import TaskReference
from zenfdi.orchestrator.analysis.accommodation import plant_points, reported_events, team_track
from zenfdi.orchestrator.analysis.accommodation_report import cut_short
from zenfdi.orchestrator.results.traces import save_npz
from zenfdi.scenario import load_scenario
from zenfdi.stats import AccommodationEvent, AgentStats, Drops, Percentiles
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header

SCENARIO = load_scenario(CONFIGS / "accommodation.yaml")  # 5 robots on a line 0.4 m apart, 50 Hz agents


def stats(robot: int, events: list[AccommodationEvent]) -> AgentStats:
    return AgentStats(
        robot=robot,
        ticks=1,
        catch_up_ticks=0,
        published=1,
        dropped=Drops(total=0),
        links={},
        pose_age_s=Percentiles(count=0),
        accommodation=events,
    )


def exclude(t: float, observer: int, robot: int) -> dict[str, Any]:
    return {"t": t, "observer": observer, "kind": "exclude", "robot": robot, "value": [1.0]}


def test_the_events_an_agent_reports_cross_the_wire_and_come_back_in_the_batchs_order():
    late = AccommodationEvent(t=2.0, observer=1, kind="exclude", robot=2, value=[0.5])
    early = AccommodationEvent(t=1.0, observer=2, kind="compensate", robot=2)
    agents = {}
    for robot, events in ((1, [late]), (2, [early, late.model_copy(update={"observer": 2})])):
        final = msg.AgentFinal(Header(robot, 1, 0.0, 0.0), stats(robot, events))
        agents[robot] = msg.decode(msg.AgentFinal, msg.encode(final), msg.Expect.robot(5, robot)).stats
    assert [(e["t"], e["observer"], e["kind"]) for e in reported_events(agents)] == [
        (1.0, 2, "compensate"),
        (2.0, 1, "exclude"),
        (2.0, 2, "exclude"),
    ]


def test_the_team_rebuilt_from_the_events_closes_the_line_up_from_the_tick_after_the_exclusion():
    dt = SCENARIO.agent_dt
    t = np.arange(200) * dt
    switch = 100 * dt
    events = [exclude(switch, observer, 2) for observer in (1, 2, 3, 4, 5)]
    desired, members = team_track(SCENARIO, events, t)
    base = TaskReference.compile(SCENARIO.task, 5)
    assert np.allclose(desired[100], base.positions_at(float(t[100]))[0])  # the switch tick itself: unchanged
    assert members[100].all() and not members[101, 1] and members[101].sum() == 4
    kept = desired[150][members[150]]
    along = np.sort(kept[:, 1])
    assert np.allclose(np.diff(along), 0.4)  # four robots, still 0.4 m apart
    assert np.allclose(kept.mean(axis=0), base.positions_at(float(t[150]))[0].mean(axis=0))  # same centroid
    assert np.allclose(np.sort(desired[99][:, 1])[[0, -1]], np.sort(base.positions_at(float(t[99]))[0][:, 1])[[0, -1]])


def test_the_team_is_seen_by_the_first_robot_still_in_it_once_robot_1_has_left_or_halted():
    dt = SCENARIO.agent_dt
    t = np.arange(60) * dt
    # robot 1 excludes itself at tick 10 and robot 4 at tick 20 (nobody else does): the team as robot 2 sees it
    events = [exclude(10 * dt, 1, 1), exclude(20 * dt, 1, 4), exclude(30 * dt, 2, 5)]
    _desired, members = team_track(SCENARIO, events, t)
    assert members[11].all() and members[21].all()  # from tick 11 on robot 2's view, which has everybody
    assert members[31].tolist() == [True, True, True, True, False]
    halted = [{"t": 5 * dt, "observer": 1, "kind": "halt", "robot": 3, "value": []}, exclude(5 * dt, 2, 3)]
    _desired, members = team_track(SCENARIO, halted, t)
    assert members[6].tolist() == [True, True, False, True, True]  # robot 1 halted: robot 2's team


def test_the_plants_positions_are_taken_at_the_agent_ticks_it_recorded(tmp_path: Path):
    (tmp_path / "traces").mkdir()
    when = np.arange(0.0, 0.5, SCENARIO.plant_dt)
    points = np.stack([np.stack([when + r, -when], axis=1) for r in range(5)], axis=1)  # (T, 5, 2)
    save_npz(tmp_path / "traces" / "plant.npz", {"t": when, "points": points})
    t, sampled = plant_points(tmp_path, SCENARIO)
    assert t[0] == 0.0 and t[-1] <= when[-1] and np.allclose(np.diff(t), SCENARIO.agent_dt)
    assert np.allclose(sampled[:, 3, 0], t + 3) and np.allclose(sampled[:, 0, 1], -t)


def test_an_exclusion_too_close_to_the_end_is_cut_short_not_failed():
    assert cut_short({"recovery": None, "window": 0.44})
    assert not cut_short({"recovery": None, "window": 12.0})  # had its 10 s and did not recover
    assert not cut_short({"recovery": 0.8, "window": 0.9})
    assert not cut_short({"recovery": None})  # an older accommodation.json, without the window
