"""``command_values``, the ROS 2 adapter's direct reading of a command, against ``decode(Command, ...)``:
the same values for every message ``decode`` accepts, the same error for every one it refuses."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zenfdi.errors import WireError
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import MAX_PAYLOAD_BYTES, Header

EXPECT = msg.Expect.robot(5, 3)
DROP = object()  # a field left out of the message


def reference(payload: bytes) -> tuple[int, float, float] | str:
    try:
        command = msg.decode(msg.Command, payload, EXPECT)
    except WireError as exc:
        return f"{type(exc).__name__}: {exc}"
    ux, uy = command.u.tolist()
    return command.header.seq, ux, uy


def direct(payload: bytes) -> tuple[int, float, float] | str:
    try:
        return msg.command_values(payload, EXPECT)
    except WireError as exc:
        return f"{type(exc).__name__}: {exc}"


def plain(**changes: object) -> dict[str, object]:
    body: dict[str, object] = {
        "v": 1,
        "k": "cmd",
        "s": 3,
        "q": 7,
        "t": 1.5,
        "w": 1.7e9,
        "u": np.array([0.25, -1.0]).tobytes(),
    }
    body.update(changes)
    return {k: v for k, v in body.items() if v is not DROP}


def test_a_plain_command_reads_as_decode_reads_it():
    payload = msg.encode(msg.Command(Header(3, 41, 2.5, 1.7e9), np.array([0.125, -0.5])))
    assert msg.command_values(payload, EXPECT) == (41, 0.125, -0.5) == reference(payload)


def test_a_plain_command_is_read_without_the_message_object(monkeypatch):
    payload = msg.encode(msg.Command(Header(3, 41, 2.5, 1.7e9), np.array([0.125, -0.5])))

    def refuse(*_args: object) -> None:
        raise AssertionError("the plain form went the long way")

    monkeypatch.setattr(msg, "decode", refuse)
    assert msg.command_values(payload, EXPECT) == (41, 0.125, -0.5)


# every check of decode, each failed once; and variants decode accepts that the direct form does not hold
ODD_FIELDS = {
    "v": [2, 1.0, True, "1", DROP],
    "k": ["y", b"cmd", None, DROP],
    "s": [4, 0, -1, True, 3.0, DROP],
    "q": [-1, True, 1.0, 2**64 - 1, DROP],
    "t": [1, math.nan, math.inf, "1.5", True, DROP],
    "w": [2, -math.inf, None, DROP],
    "u": [
        b"",
        bytes(8),
        bytes(24),
        "ab",
        np.array([math.nan, 0.0]).tobytes(),
        np.array([0.0, math.inf]).tobytes(),
        DROP,
    ],
    "extra": [1, "x", b"x" * MAX_PAYLOAD_BYTES],
}


@pytest.mark.parametrize(("field", "value"), [(f, v) for f, vs in ODD_FIELDS.items() for v in vs])
def test_an_odd_field_gives_what_decode_gives(field, value):
    payload = msgpack.packb(plain(**{field: value}), use_bin_type=True)
    assert direct(payload) == reference(payload), (field, value)


@pytest.mark.parametrize(
    "payload", [b"", b"\xc1", b"\x93\x01\x02\x03", msgpack.packb([1, 2]), msgpack.packb({1: 2}), bytes(100)]
)
def test_garbage_gives_what_decode_gives(payload):
    assert isinstance(direct(payload), str)
    assert direct(payload) == reference(payload)


values = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.binary(max_size=24),
)


@settings(max_examples=400, deadline=None)
@given(
    changes=st.dictionaries(st.sampled_from(["v", "k", "s", "q", "t", "w", "u"]), values, max_size=3),
    u=st.tuples(st.floats(), st.floats()),
)
def test_any_message_gives_what_decode_gives(changes, u):
    payload = msgpack.packb(plain(**{"u": np.array(u).tobytes(), **changes}), use_bin_type=True)
    assert direct(payload) == reference(payload)
