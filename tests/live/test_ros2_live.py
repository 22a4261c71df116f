"""The ROS 2 adapter on loopback: ``zenfdi run`` of a ``ros2`` plant, the team a fake ROS 2 node
(tests/support/fake_ros2.py, zenoh-python and rosbags, rmw_zenoh's conventions written out on its own).

The paper's two faults are flagged by every observer with no false alarm, through the adapter, as with
the plant; what the adapter publishes carries rmw_zenoh's keys, attachments and tokens.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from tests.conftest import CONFIGS
from tests.support.fake_ros2 import DIAG, POSE_ARRAY, FakeTeam, gid_of, key_of, token_of
from tests.support.processes import Zenfdi, wait_until
from zenfdi.endpoints import free_port
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.placement import initial_positions
from zenfdi.scenario import load_scenario, parse_yaml, scenario_from_dict

pytestmark = pytest.mark.integration

SCENARIO = CONFIGS / "paper-experiment-ros2.yaml"
FAULTS = "[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 10.0}, {robot: 2, kind: stop, start: 12.0}]"
STORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.mark.timeout(240)
def test_a_ros2_team_through_the_adapter_is_diagnosed_like_the_plant(tmp_path, processes):
    scenario = load_scenario(SCENARIO)
    count = scenario.robots.count
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = Zenfdi(
        "run",
        str(SCENARIO),
        "--out",
        str(tmp_path),
        "--no-figures",
        "--run-id",
        "ros2live",
        "--listen",
        endpoint,
        "--no-acl",
        "--set",
        "duration=30",
        "--set",
        f"faults={FAULTS}",
        registry=processes,
    )
    outs = [
        key_of(0, f"/zenfdi/robot_{i}/{what}", kind)
        for i in range(1, count + 1)
        for what, kind in (("estimate", POSE_ARRAY), ("diagnostics", DIAG), ("alarms", DIAG))
    ]
    team = None
    try:
        pids = run.child_pids()
        assert "ros2" in pids and "plant" not in pids, pids
        points = initial_positions(scenario.robots, scenario.seed)
        team = FakeTeam(endpoint, points, scenario.robots.heading, scenario.plant.offset, listen=tuple(outs))
        assert run.wait(timeout=180) == 0, "\n".join(run.lines[-30:])
        # the adapter's tokens, as the ROS 2 graph sees them (ros2 topic list reads these)
        adapter = [t for t in team.tokens if "/%zenfdi/adapter" in t]
        zid = adapter[0].split("/")[2]
        node = token_of(0, zid, 0, 0, "NN", "/zenfdi", "adapter")
        assert node in team.tokens, adapter
        for i in range(1, count + 1):
            mp = [t for t in adapter if f"/MP/%/%zenfdi/adapter/%zenfdi%robot_{i}%estimate/" in t]
            assert len(mp) == 1 and mp[0].endswith("/::,10:,:,:,,"), mp
            assert any(
                f"/MS/%/%zenfdi/adapter/%robot{i}%pose/geometry_msgs::msg::dds_::PoseStamped_/" in t for t in adapter
            )
            assert any(
                f"/MP/%/%zenfdi/adapter/%robot{i}%cmd_vel/geometry_msgs::msg::dds_::Twist_/" in t for t in adapter
            )
        assert not any(team.tokens[t] for t in adapter), "the adapter's tokens outlived it"
    finally:
        if team is not None:
            team.close()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["false_alarms"] == [], summary["false_alarms"]
    assert all(f["detected_by_all"] for f in summary["faults"]), [f["detected_by"] for f in summary["faults"]]
    # as with the plant: the same scenario on the emulated plant (lockstep) flags them as soon, within a second
    data = scenario.model_dump(mode="json")
    data.update(duration=30.0, faults=parse_yaml(FAULTS))
    data["plant"]["kind"] = "emulated"
    lockstep = simulate(scenario_from_dict(data), tmp_path / "lockstep", figures=False)
    for ours, plant in zip(summary["faults"], lockstep.faults, strict=True):
        assert ours["robot"] == plant.robot
        assert abs(ours["delay"]["median"] - plant.delay.median) < 1.0, (ours["delay"], plant.delay)

    # every sample carries the attachment: sequence numbers 1, 2, ... and the GID of its publisher's token
    tokens = {t.split("/")[9]: t for t in adapter if t.split("/")[5] == "MP"}
    for i in range(1, count + 1):
        key = key_of(0, f"/zenfdi/robot_{i}/estimate", POSE_ARRAY)
        heard = team.heard[key]
        assert len(heard.payloads) > 10, key
        sequences = [a[0] for a in heard.attachments]
        assert sequences == list(range(1, len(sequences) + 1))
        assert {a[2] for a in heard.attachments} == {gid_of(tokens[f"%zenfdi%robot_{i}%estimate"])}
        estimate = STORE.deserialize_cdr(heard.payloads[-1], POSE_ARRAY)
        assert len(estimate.poses) == count and estimate.header.frame_id == "map"
        diagnostics = STORE.deserialize_cdr(
            team.heard[key_of(0, f"/zenfdi/robot_{i}/diagnostics", DIAG)].payloads[-1], DIAG
        )
        assert [s.hardware_id for s in diagnostics.status] == [f"robot_{k}" for k in range(1, count + 1)]
        assert all({v.key for v in s.values} == {"residual", "threshold", "t"} for s in diagnostics.status)
    # the alarms topic shows each detection as an ERROR status on the faulty robot, by every observer that raised it
    raised = set()
    for i in range(1, count + 1):
        for payload in team.heard[key_of(0, f"/zenfdi/robot_{i}/alarms", DIAG)].payloads:
            for status in STORE.deserialize_cdr(payload, DIAG).status:
                if status.level == 2:
                    raised.add((i, status.hardware_id))
    for fault in summary["faults"]:
        assert {(int(i), f"robot_{fault['robot']}") for i in fault["detected_by"]} <= raised
    # and the robots got their commands with attachments, sequence numbers counting up
    assert wait_until(lambda: all(len(team.commands_seen[i]) > 100 for i in range(1, count + 1)), 1.0)
    for i in range(1, count + 1):
        sequences = [a[0] for a in team.commands_seen[i]]
        assert sequences == sorted(sequences) and sequences[0] >= 1


@pytest.mark.timeout(120)
def test_the_out_side_alone_on_the_robots_own_router_beside_the_emulated_plant(tmp_path, processes):
    """ros2.enabled with the emulated plant, and ros2.connect: the adapter's ROS 2 side is a second
    session, a client of the ROS 2 side's own router (here the fake node's, as rmw_zenohd would be),
    and nothing of ROS 2 crosses the run's router."""
    scenario = load_scenario(CONFIGS / "paper-simulation.yaml")
    count = scenario.robots.count
    run_endpoint, ros_endpoint = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    outs = tuple(key_of(0, f"/team/robot_{i}/diagnostics", DIAG) for i in range(1, count + 1))
    ros_side = FakeTeam(ros_endpoint, np.zeros((0, 2)), 0.0, 0.05, listen=outs, router=True)
    try:
        run = Zenfdi(
            "run",
            str(CONFIGS / "paper-simulation.yaml"),
            *("--out", str(tmp_path), "--no-figures", "--run-id", "ros2out", "--listen", run_endpoint, "--no-acl"),
            *("--set", "duration=4", "--set", "faults=[]", "--set", "ros2={enabled: true, namespace: /team}"),
            *("--set", f"ros2.connect=[{ros_endpoint}]"),
            registry=processes,
        )
        pids = run.child_pids()
        assert {"ros2", "plant"} <= set(pids), pids
        probe = FakeTeam(run_endpoint, np.zeros((0, 2)), 0.0, 0.05, listen=("0/**", "@ros2_lv/**"))
        try:
            assert run.wait(timeout=90) == 0, "\n".join(run.lines[-30:])
            assert not probe.heard and not probe.tokens.keys() - {t for t in probe.tokens if "/fake_team" in t}
        finally:
            probe.close()
    finally:
        ros_side.close()
    for key in outs:
        assert len(ros_side.heard[key].payloads) >= 3, key
        _, _, gid = ros_side.heard[key].attachments[-1]
        assert len(gid) == 16
    assert any("/NN/%/%team/adapter" in t for t in ros_side.tokens)
