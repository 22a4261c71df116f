"""Wire format, typed messages and the in-memory bus."""

from __future__ import annotations

import math
import threading

import msgpack
import numpy as np
import pytest

from zenfdi.bus.memory import MemoryBus
from zenfdi.errors import WireError
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header, pack
from zenfdi.wire.keys import key_matches

FIVE = msg.Expect.any_robot(5)


def test_estimate_round_trip_keeps_header_and_vector():
    y = np.arange(10.0).reshape(5, 2)
    decoded = msg.decode(msg.Estimate, msg.encode(msg.Estimate(Header(3, 7, 1.25, 100.5), y)), FIVE)
    assert decoded.header == Header(3, 7, 1.25, 100.5)
    assert np.array_equal(decoded.y, y)


@pytest.mark.parametrize(
    "payload, message",
    [
        (b"\xc1\xc1garbage", "undecodable"),
        (msgpack.packb([1, 2, 3]), "expected a msgpack map"),
        (msgpack.packb({"v": 99, "k": "y", "s": 1, "q": 0, "t": 0.0, "w": 0.0}), "schema 1"),
        (msgpack.packb({"v": True, "k": "y", "s": 1, "q": 0, "t": 0.0, "w": 0.0}), "schema 1"),  # a bool is no version
        (pack("cmd", Header(1, 0, 0.0, 0.0), {"u": np.zeros(2)}), "expected a 'y' message"),
        (pack("y", Header(9, 0, 0.0, 0.0), {"y": np.zeros((5, 2))}), "sender in 1..5"),
        (pack("y", Header(1, 0, math.nan, 0.0), {"y": np.zeros((5, 2))}), "finite float times"),
    ],
)
def test_bad_headers_are_rejected_with_what_was_expected(payload, message):
    with pytest.raises(WireError, match=message):
        msg.decode(msg.Estimate, payload, FIVE)


def test_wrong_length_and_nan_vectors_are_rejected():
    with pytest.raises(WireError, match=r"expected 80 bytes \(shape \(5, 2\)\) but found 120"):
        msg.decode(msg.Estimate, pack("y", Header(1, 0, 0.0, 0.0), {"y": np.zeros((5, 3))}), FIVE)
    bad = np.zeros((5, 2))
    bad[2, 1] = np.inf
    with pytest.raises(WireError, match="NaN or inf"):
        msg.decode(msg.Estimate, msg.encode(msg.Estimate(Header(1, 0, 0.0, 0.0), bad)), FIVE)


def test_alarm_fields_are_checked_by_type_and_range():
    header = Header(2, 1, 3.0, 0.0)
    good = {"target": 4, "raised": True, "residual": 0.5, "threshold": 0.1}
    assert msg.decode(msg.AlarmChange, pack("alarm", header, good), FIVE).target == 4
    for field, value, needle in (
        ("target", 6, "in 1..5"),
        ("target", True, "integer"),
        ("raised", 1, "true or false"),
        ("residual", "x", "number"),
        ("threshold", math.inf, "finite"),
    ):
        with pytest.raises(WireError, match=needle):
            msg.decode(msg.AlarmChange, pack("alarm", header, {**good, field: value}), FIVE)


def test_key_matching_follows_zenoh_wildcards():
    assert key_matches("zenfdi/r/robot/*/y", "zenfdi/r/robot/3/y")
    assert not key_matches("zenfdi/r/robot/*/y", "zenfdi/r/robot/3/pose")
    assert key_matches("zenfdi/**", "zenfdi/r/robot/3/y")
    assert not key_matches("zenfdi/r/*/start", "zenfdi/r/@ctl/start")
    assert not key_matches("zenfdi/**", "zenfdi/r/@ctl/start")


def test_memory_bus_keeps_the_newest_depth_samples_and_liveliness():
    clock = [0.0]
    bus = MemoryBus(clock=lambda: clock[0])
    sub = bus.subscribe("a/*", depth=2)
    for i in range(3):
        clock[0] = float(i)
        bus.publish(f"a/{i}", bytes([i]))
    assert sub.drain() == [("a/1", b"\x01", 1.0), ("a/2", b"\x02", 2.0)]
    assert sub.drain() == []
    token = bus.declare_alive("live/1")
    watch = bus.watch_alive("live/*")
    token.undeclare()
    assert watch.drain() == [("live/1", True), ("live/1", False)]


def test_memory_alive_watch_wakes_a_waiting_thread():
    bus = MemoryBus()
    watch = bus.watch_alive("live/*")
    threading.Timer(0.05, lambda: bus.declare_alive("live/7")).start()
    assert watch.wait(5.0)
    assert watch.drain() == [("live/7", True)]
    assert not watch.wait(0.0)


def test_opening_a_session_gives_up_at_once_when_asked_to_stop_and_not_before():
    import time

    from zenfdi.bus.zenoh_bus import open_session, zenoh_config
    from zenfdi.endpoints import free_port
    from zenfdi.errors import RunError

    conf = zenoh_config("client", connect=[f"tcp/127.0.0.1:{free_port()}"])  # no router there
    asked = time.monotonic()
    with pytest.raises(KeyboardInterrupt):  # what Ctrl-C would raise: the CLI exits 130
        open_session(conf, wait=60.0, stopped=lambda: time.monotonic() - asked > 0.3)
    assert time.monotonic() - asked < 10.0  # not the 60 s of --wait
    with pytest.raises(RunError, match="could not open a session"):
        open_session(zenoh_config("client", connect=[f"tcp/127.0.0.1:{free_port()}"]), wait=0.2)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("stamped", [True, False])
def test_a_zenoh_subscription_keeps_the_newest_depth_samples_in_order_stamped_or_queued(stamped):
    import time

    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.endpoints import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohBus.open(zenoh_config("router", listen=[endpoint])) as router,
        ZenohBus.open(zenoh_config("client", connect=[endpoint])) as client,
    ):
        sub = client.subscribe("a/*", depth=3, stamped=stamped)
        marker = client.subscribe("done", depth=1)
        router.advertise("a/x")
        before = time.time()
        deadline = time.monotonic() + 30
        while not marker.drain():  # the subscriptions are in place once a marker gets through
            router.publish("done", b"")
            if time.monotonic() > deadline:
                pytest.fail("no sample reached the client within 30 s")
            time.sleep(0.01)
        sub.drain()
        for i in range(5):
            router.publish(f"a/{i}", bytes([i]))
        router.publish("done", b"")
        while not marker.drain():  # the router sends in order: a/0..a/4 came before this marker
            if time.monotonic() > deadline:
                pytest.fail("the samples did not reach the client within 30 s")
            time.sleep(0.01)
        drained = sub.drain()
    assert [(key, payload) for key, payload, _ in drained] == [("a/2", b"\x02"), ("a/3", b"\x03"), ("a/4", b"\x04")]
    assert all(before <= received <= time.time() for _, _, received in drained)
