"""Every message decoder against anything: any bytes, and any well-formed msgpack map with any types in
the known fields, either decodes into a valid message or raises WireError (dropped and counted by the
receiver) — never anything else."""

from __future__ import annotations

import math

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from zenfdi.errors import WireError
from zenfdi.wire import messages as msg

KINDS = [
    msg.Estimate,
    msg.Pose,
    msg.Command,
    msg.AlarmChange,
    msg.LinkAlarmChange,
    msg.AgentTelemetry,
    msg.PlantTelemetry,
    msg.PlantEvent,
    msg.AgentFinal,
    msg.PlantFinal,
    msg.Start,
    msg.Stop,
    msg.FaultChange,
    msg.LinkChange,
    msg.ScenarioAnswer,
    msg.InjectRequest,
    msg.InjectAnswer,
    msg.RecoveryRequest,
]
COUNT = 3
EXPECT = {kind: msg.Expect(COUNT, range(COUNT + 1)) for kind in KINDS}
FIELDS = [
    "y",
    "x",
    "a",
    "u",
    "target",
    "raised",
    "residual",
    "threshold",
    "source",
    "age",
    "rows",
    "time",
    "x_hat",
    "points",
    "heading",
    "command",
    "faulty",
    "what",
    "robot",
    "stats",
    "start_wall",
    "run",
    "action",
    "fault",
    "end",
    "settings",
    "yaml",
    "entry",
    "index",
    "ok",
    "message",
    "seqs",
]

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=200),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)
floats = st.floats(allow_nan=True, allow_infinity=True)


def arrays(length: int) -> st.SearchStrategy[bytes]:
    return st.lists(floats, min_size=length, max_size=length).map(lambda v: np.array(v, dtype="<f8").tobytes())


def field_values() -> st.SearchStrategy[object]:
    return st.one_of(values, arrays(2), arrays(COUNT * 2), arrays(COUNT))


@st.composite
def maps(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from([k.KIND for k in KINDS] + ["nonsense"]))
    body = {
        "v": draw(st.one_of(st.just(1), values)),
        "k": kind,
        "s": draw(st.one_of(st.integers(-2, COUNT + 2), values)),
        "q": draw(st.one_of(st.integers(0, 10), values)),
        "t": draw(st.one_of(floats, values)),
        "w": draw(st.one_of(floats, values)),
    }
    for name in draw(st.lists(st.sampled_from(FIELDS), max_size=8, unique=True)):
        body[name] = draw(field_values())
    return msgpack.packb(body, use_bin_type=True)


def check(payload: bytes) -> None:
    for kind in KINDS:
        try:
            decoded = msg.decode(kind, payload, EXPECT[kind])
        except WireError:
            continue
        assert math.isfinite(decoded.header.t) and math.isfinite(decoded.header.wall)
        for value in vars(decoded).values():
            if isinstance(value, np.ndarray):
                assert np.isfinite(value).all()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_any_bytes_decode_or_are_refused_with_a_wire_error(payload):
    check(payload)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(maps())
def test_any_well_formed_map_decodes_into_a_valid_message_or_is_refused(payload):
    check(payload)
