"""The emulator's run.mcap, and ``zenfdi run --live 0`` seen by a WebSocket client (no viewer): the
server's info, the advertisements of the named channels, messages decoded with the schemas advertised
whose run times advance; and a client that connects, subscribes and then stops reading does not slow
the run."""

from __future__ import annotations

import base64
import contextlib
import json
import resource
import socket
import struct
import time

import pytest

from tests.conftest import CONFIGS
from tests.support.foxglove_read import Schemas, check_recording, well_known
from tests.support.processes import Zenfdi, wait_until
from zenfdi.orchestrator.foxglove.channels import channel_specs
from zenfdi.orchestrator.foxglove.outlets import LiveServer
from zenfdi.orchestrator.results.summary import read_summary

websockets_sync = pytest.importorskip("websockets.sync.client")
ConnectionClosed = pytest.importorskip("websockets.exceptions").ConnectionClosed

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30's server accepts (and nothing older)
FAULTS = "[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 3.0, end: 6.0}]"
DURATION = 10.0
MESSAGE_DATA = 0x01  # server binary opcode: subscription id (u32), log time (u64, ns), payload


@pytest.mark.integration
def test_live_view_and_emulator_recording(tmp_path, processes):
    out = tmp_path / "emulator"
    run = Zenfdi(
        "run",
        str(CONFIGS / "paper-simulation.yaml"),
        "--out",
        str(out),
        "--no-figures",
        "--set",
        f"duration={DURATION}",
        "--set",
        f"faults={FAULTS}",
        "--live",
        "0",
        registry=processes,
    )
    match = run.expect(r"live view: (ws://127\.0\.0\.1:(\d+))", 60)
    url, port = match.group(1), int(match.group(2))
    with contextlib.ExitStack() as stack:
        # a viewer that subscribes to everything and then stops reading: its client holds one message,
        # its socket a 4 kB window
        tight = socket.socket()
        tight.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        tight.connect(("127.0.0.1", port))
        stalled = stack.enter_context(websockets_sync.connect(url, sock=tight, subprotocols=[SUBPROTOCOL], max_queue=1))
        viewer = stack.enter_context(websockets_sync.connect(url, subprotocols=[SUBPROTOCOL]))
        assert viewer.subprotocol == SUBPROTOCOL
        info = json.loads(viewer.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == "zenfdi"
        advertise = json.loads(viewer.recv(timeout=10))
        assert advertise["op"] == "advertise"
        channels = {c["id"]: c for c in advertise["channels"]}
        topics = {c["topic"]: c for c in channels.values()}
        named = {"/team/poses", "/team/robots", "/team/labels", "/team/paths", "/alarms", "/alarms/spans", "/injected"}
        named |= {f"/observer/{i}/{kind}" for i in range(1, 6) for kind in ("estimate", "residual", "links")}
        assert named <= set(topics)
        for topic, channel in topics.items():
            assert channel["schemaName"] == well_known(topic) and channel["encoding"] == "protobuf"
        subscribe = [{"id": n, "channelId": c} for n, c in enumerate(channels)]
        for client in (viewer, stalled):
            client.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
        by_subscription = {n: channels[c] for n, c in enumerate(channels)}
        schemas = {c["id"]: Schemas.parse(base64.b64decode(c["schema"])) for c in channels.values()}
        seen: dict[str, list[tuple[int, float]]] = {"/observer/1/residual": [], "/team/poses": []}
        while len(seen["/observer/1/residual"]) < 100:
            frame = viewer.recv(timeout=30)
            if not isinstance(frame, bytes) or frame[0] != MESSAGE_DATA:
                continue
            subscription, ns = struct.unpack_from("<IQ", frame, 1)
            channel = by_subscription[subscription]
            if channel["topic"] in seen:
                message = schemas[channel["id"]].decode(channel["schemaName"], frame[13:])
                t = message["t"] if "t" in message else message["timestamp"]["seconds"]
                seen[channel["topic"]].append((ns, t))
        residuals = seen["/observer/1/residual"]
        times = [t for _, t in residuals]
        assert times == sorted(times) and times[-1] - times[0] >= 1.0  # 100 ticks at 50 Hz: run time advances
        offsets = {round(ns / 1e9 - t, 4) for ns, t in residuals}
        assert len(offsets) == 1  # log time = the run's wall-clock start + run time
        assert seen["/team/poses"]
        viewer.close()
        assert run.wait(timeout=120) == 0, "\n".join(run.lines[-20:])
        received = 0  # what the stalled viewer's buffers held (in 10 s the SDK's backlog and the sockets' hold it all)
        with contextlib.suppress(TimeoutError, ConnectionClosed):
            while True:
                received += isinstance(stalled.recv(timeout=2), bytes)
    summary = read_summary(out / "summary.json")
    assert summary.timing is not None and summary.timing.missed_tick_fraction is not None
    assert summary.timing.missed_tick_fraction < 0.05  # as without a viewer (tests/test_emulator.py)
    assert summary.recorded_until >= DURATION - 0.5
    recording = check_recording(out, "emulator")
    assert recording.metadata["summary"]["live_dropped"].isdigit()
    assert received > 0


def test_a_stalled_viewer_costs_the_server_bounded_memory():
    """400 MB offered to a viewer that never reads: the SDK drops its oldest, this process holds a bounded
    backlog, and the offering never blocks."""
    specs = channel_specs(1)
    server = LiveServer(specs, "127.0.0.1", 0)
    try:
        tight = socket.socket()
        tight.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        tight.connect(("127.0.0.1", server.port))
        with websockets_sync.connect(server.url, sock=tight, subprotocols=[SUBPROTOCOL], max_queue=1) as stalled:
            json.loads(stalled.recv(timeout=10))  # serverInfo
            advertise = json.loads(stalled.recv(timeout=10))
            poses = next(c["id"] for c in advertise["channels"] if c["topic"] == "/team/poses")
            stalled.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 0, "channelId": poses}]}))
            assert wait_until(server.channels["/team/poses"].has_sinks, 10)  # the server took the subscription
            before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            payload = bytes(4096)
            for n in range(100_000):
                server.log("/team/poses", payload, n)
                if n % 1000 == 0:
                    time.sleep(0.001)  # a run's pace: the live thread gets its turns
            grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
            received = 0
            with contextlib.suppress(TimeoutError):
                while True:
                    received += isinstance(stalled.recv(timeout=1), bytes)
    finally:
        server.close()
    print(f"grown {grown_mb:.0f} MB, received {received}, dropped in the queue {server.dropped}")
    assert grown_mb < 150, grown_mb  # 400 MB offered
    assert received < 50_000, received  # most of it was dropped for the stalled viewer
