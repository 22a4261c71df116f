"""run.mcap read back with mcap's reader (no viewer): channels and schemas, message counts against the
trace rows, absolute rising times, residuals and thresholds equal to the .npz traces (to float32), alarm
raise and clear times equal to alarms.jsonl; for a lockstep run and ``zenfdi export``. The emulator's
recording and the live server are tested on a real run in tests/live/test_foxglove_live.py."""

from __future__ import annotations

import base64
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support.foxglove_read import Recording, check_recording
from tests.support.processes import wait_until
from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.foxglove.export import export
from zenfdi.orchestrator.foxglove.proto import file_descriptor_set, residuals
from zenfdi.orchestrator.lockstep.runner import simulate

# an additive fault that ends (its alarms clear) and a stop fault that lasts (its alarms stay up)
FAULTS = [
    {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 4.0, "end": 9.0},
    {"robot": 2, "kind": "stop", "start": 10.0},
]
SECOND = 1_000_000_000


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("foxglove") / "run"
    simulate(scenario_variant(duration=20.0, faults=FAULTS), folder, figures=False)
    return folder


def test_the_lockstep_recording_is_the_run(lockstep_run):
    recording = check_recording(lockstep_run, "lockstep")
    cleared = [m for _, m in recording.messages["/alarms/spans"] if "end_time" in m]
    assert cleared and len(cleared) < len(recording.messages["/alarms/spans"])  # both kinds were checked
    # the faulty robots are marked while their fault acts, and only then
    start = int(recording.metadata["run"]["start_wall_ns"])
    robots = recording.messages["/team/robots"]
    assert len(robots) == 10 * 20  # 10 Hz
    for ns, cloud in robots:
        t = (ns - start) / SECOND
        offsets = {f["name"]: f.get("offset", 0) for f in cloud["fields"]}
        rows = np.frombuffer(cloud["data"], dtype="u1").reshape(-1, cloud["point_stride"])
        numbers = rows[:, offsets["robot"] : offsets["robot"] + 2].copy().view("<u2").ravel()
        faulty = {int(k) for k, bad in zip(numbers, rows[:, offsets["faulty"]], strict=True) if bad}
        expected = ({3} if 4.0 <= t < 9.0 else set()) | ({2} if t >= 10.0 else set())
        assert faulty == expected, t
        assert all(rows[numbers == k, offsets["red"]][0] == 255 for k in faulty)  # drawn red


def test_export_writes_what_the_run_recorded(lockstep_run, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(lockstep_run, old)
    (old / "run.mcap").unlink()  # a folder recorded before run.mcap existed
    started = time.time()
    assert export(old) == old / "run.mcap"
    assert time.time() - started < 60  # bounded; its speed is measured in bench/run_view.py
    exported, recorded = check_recording(old, "lockstep"), Recording.read(lockstep_run / "run.mcap")
    assert exported.counts == recorded.counts
    shift = int(exported.metadata["run"]["start_wall_ns"]) - int(recorded.metadata["run"]["start_wall_ns"])
    for topic, field in (("/observer/2/residual", "residual"), ("/team/poses", "poses"), ("/alarms", "message")):
        assert [(ns - shift, m[field]) for ns, m in exported.messages[topic]] == [
            (ns, m[field]) for ns, m in recorded.messages[topic]
        ]


def test_export_of_a_folder_that_is_not_one_says_so(tmp_path):
    with pytest.raises(ZenfdiError, match="expected a results folder"):
        export(tmp_path)


def test_no_mcap_when_the_scenario_says_so(tmp_path):
    simulate(scenario_variant(duration=1.0, outputs={"mcap": False}), tmp_path / "run", figures=False)
    assert not (tmp_path / "run" / "run.mcap").exists() and (tmp_path / "run" / "summary.json").exists()


def test_our_schemas_are_valid_descriptor_sets():
    protobuf = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf import descriptor_pool, message_factory

    for name in ("Residuals", "LinkTimes"):
        descriptors = protobuf.FileDescriptorSet.FromString(file_descriptor_set(name))
        pool = descriptor_pool.DescriptorPool()
        for file in descriptors.file:
            pool.Add(file)
        message = message_factory.GetMessageClass(pool.FindMessageTypeByName(f"zenfdi.{name}"))()
        assert message.DESCRIPTOR.fields_by_name["t"].number == 1
        if name == "Residuals":  # and the bytes we write are what protobuf reads
            message.ParseFromString(residuals(1.5, 2, np.array([0.25, 3.0]), np.array([1.0, 2.0])))
            read = (message.t, message.observer, list(message.residual), list(message.threshold))
            assert read == (1.5, 2, [0.25, 3.0], [1.0, 2.0])


def test_the_layout_shows_channels_the_paper_run_has():
    """configs/paper-run.foxglove-layout.json: every panel it places is configured, every topic it names
    is a channel of the paper run, and its plots are residual against threshold of the paper's faulty
    robots at every observer."""
    import json

    from tests.conftest import CONFIGS
    from zenfdi.orchestrator.foxglove.channels import channel_specs
    from zenfdi.scenario import load_scenario

    layout = json.loads((CONFIGS / "paper-run.foxglove-layout.json").read_text())
    paper = load_scenario(CONFIGS / "paper-simulation.yaml")
    topics = {spec.topic for spec in channel_specs(paper.robots.count)}

    def placed(node):
        return [node] if isinstance(node, str) else placed(node["first"]) + placed(node["second"])

    panels = placed(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    named = set()
    plotted = set()
    for panel in panels:
        config = layout["configById"][panel]
        named |= set(config.get("topics", {}))
        named |= {config["topicToRender"]} if "topicToRender" in config else set()
        for path in config.get("paths", []):
            topic, _, field = path["value"].partition(".")
            named.add(topic)
            name, index = field.rstrip("]").split("[")
            plotted.add((topic, name, int(index) + 1))
    assert named <= topics and {"/team/paths", "/team/robots", "/alarms"} <= named
    faulty = {f.robot for f in paper.faults}
    expected = {
        (f"/observer/{i}/residual", kind, k)
        for i in range(1, paper.robots.count + 1)
        for k in faulty
        for kind in ("residual", "threshold")
    }
    assert plotted == expected


def test_poses_and_clouds_written_by_hand_read_as_the_sdk_writes_them():
    import foxglove.messages as fm

    from tests.support.foxglove_read import Schemas, ns_of
    from zenfdi.orchestrator.foxglove import channels as ch

    rng = np.random.default_rng(1)
    points, heading, x_hat = rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 4)), rng.normal(size=(3, 4, 2))
    times = [1_797_000_000_123_456_789, 1_797_000_001_000_000_000, 1_797_000_001_000_000_001]

    def vector(d: dict, names: str) -> list[float]:
        return [d.get(n, 0.0) for n in names]

    def pose_values(message: dict) -> list[list[float]]:
        return [
            vector(p.get("position", {}), "xyz") + vector(p.get("orientation", {}), "xyzw") for p in message["poses"]
        ]

    poses = Schemas.parse(fm.PosesInFrame.get_schema().data)
    for r, data in enumerate(ch.poses(times, points, heading)):
        mine = poses.decode("foxglove.PosesInFrame", data)
        sdk = poses.decode("foxglove.PosesInFrame", ch.poses_sdk(times[r], points[r], heading[r]))
        assert ns_of(mine["timestamp"]) == ns_of(sdk["timestamp"]) == times[r]
        assert mine["frame_id"] == sdk["frame_id"] == "world"
        assert np.allclose(pose_values(mine), pose_values(sdk), rtol=0, atol=1e-15)
    clouds = Schemas.parse(fm.PointCloud.get_schema().data)
    for r, data in enumerate(ch.estimates(times, x_hat)):
        mine = clouds.decode("foxglove.PointCloud", data)
        sdk = clouds.decode("foxglove.PointCloud", ch.estimate_sdk(times[r], x_hat[r]))
        assert mine == sdk


def test_simulate_live_plays_the_lockstep_run_at_its_pace(tmp_path):
    """``zenfdi simulate --live`` at pace 4: a 2 s run takes at least 0.5 s, and a viewer connected
    before it sees its residuals tick by tick, run time rising."""
    import json
    import struct
    import threading

    websockets_sync = pytest.importorskip("websockets.sync.client")
    from tests.support.foxglove_read import Schemas
    from zenfdi.orchestrator.foxglove.channels import channel_specs
    from zenfdi.orchestrator.foxglove.outlets import LiveServer

    scenario = scenario_variant(duration=2.0, faults=[])
    server = LiveServer(channel_specs(scenario.robots.count), "127.0.0.1", 0)
    times: list[float] = []
    try:
        with websockets_sync.connect(server.url, subprotocols=["foxglove.sdk.v1"]) as viewer:
            assert json.loads(viewer.recv(timeout=10))["op"] == "serverInfo"
            channels = json.loads(viewer.recv(timeout=10))["channels"]
            residual = next(c for c in channels if c["topic"] == "/observer/1/residual")
            viewer.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": residual["id"]}]}))
            assert wait_until(server.channels["/observer/1/residual"].has_sinks, 10)
            schema = Schemas.parse(base64.b64decode(residual["schema"]))
            started = time.monotonic()
            run = threading.Thread(
                target=simulate,
                args=(scenario, tmp_path / "run"),
                kwargs={"figures": False, "live": server, "pace": 4.0},
            )
            run.start()
            while len(times) < 100:  # the run's 100 ticks
                frame = viewer.recv(timeout=30)
                if isinstance(frame, bytes) and frame[0] == 1 and struct.unpack_from("<I", frame, 1)[0] == 7:
                    times.append(schema.decode("zenfdi.Residuals", frame[13:])["t"])
            run.join(timeout=60)
            elapsed = time.monotonic() - started
    finally:
        server.close()
    assert elapsed >= 2.0 / 4.0
    assert times == sorted(times) and len(set(times)) == 100
    assert (tmp_path / "run" / "run.mcap").exists()
