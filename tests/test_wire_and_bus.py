"""Wire format and the in-memory bus."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from zenfdi import wire
from zenfdi.bus import key_matches
from zenfdi.bus.memory import MemoryBus
from zenfdi.errors import WireError


def test_vector_message_round_trip():
    y = np.arange(10.0).reshape(5, 2)
    body = wire.unpack(wire.pack("y", 3, 7, 1.25, 100.5, y=y), "y", senders=range(1, 6))
    assert (body["s"], body["q"], body["t"], body["w"]) == (3, 7, 1.25, 100.5)
    assert np.array_equal(wire.array_field(body, "y", (5, 2)), y)


@pytest.mark.parametrize(
    "payload, message",
    [
        (b"\xc1\xc1garbage", "undecodable"),
        (msgpack.packb([1, 2, 3]), "expected a msgpack map"),
        (msgpack.packb({"v": 99, "k": "y", "s": 1, "q": 0, "t": 0.0, "w": 0.0}), "schema 1"),
        (wire.pack("cmd", 1, 0, 0.0, 0.0, u=np.zeros(2)), "expected a 'y' message"),
        (wire.pack("y", 9, 0, 0.0, 0.0, y=np.zeros((5, 2))), "sender in 1..5"),
        (wire.pack("y", 1, 0, math.nan, 0.0, y=np.zeros((5, 2))), "finite float times"),
    ],
)
def test_bad_headers_are_rejected_with_what_was_expected(payload, message):
    with pytest.raises(WireError, match=message):
        wire.unpack(payload, "y", senders=range(1, 6))


def test_wrong_length_and_nan_vectors_are_rejected():
    body = wire.unpack(wire.pack("y", 1, 0, 0.0, 0.0, y=np.zeros((5, 3))), "y")
    with pytest.raises(WireError, match=r"expected 80 bytes \(shape \(5, 2\)\) but found 120"):
        wire.array_field(body, "y", (5, 2))
    bad = np.zeros((5, 2))
    bad[2, 1] = np.inf
    body = wire.unpack(wire.pack("y", 1, 0, 0.0, 0.0, y=bad), "y")
    with pytest.raises(WireError, match="NaN or inf"):
        wire.array_field(body, "y", (5, 2))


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
