"""Wire format: msgpack maps with a schema version, a kind and a header (sender, sequence number,
sender run time, sender wall time); vectors as raw little-endian float64 bytes.

This module holds the codec; :mod:`zenfdi.wire.messages` the typed messages built on it. Decoding checks
everything a message promises with exact types (a bool is not an int here), finite numbers, ranges
and sizes, and raises :class:`WireError` saying what was expected and what was found; receivers drop
and count.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import msgpack
import numpy as np

from zenfdi.errors import WireError

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024  # far above the largest message of a 500-robot run
_FLOAT = np.dtype("<f8")


class Header(NamedTuple):  # a named tuple: built for every message, at a third of a frozen dataclass's cost
    """Who sent a message and when: ``sender`` is a robot number 1..N, or 0 for the plant and the
    orchestrator; ``seq`` counts the sender's messages; ``t`` is the sender's run time (s) and ``wall``
    its wall-clock time (s since the epoch) when it published."""

    sender: int
    seq: int
    t: float
    wall: float


def pack(kind: str, header: Header, fields: Mapping[str, Any]) -> bytes:
    """Encode one message; numpy arrays become float64 bytes."""
    body: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "k": kind,
        "s": header.sender,
        "q": header.seq,
        "t": float(header.t),
        "w": float(header.wall),
    }
    for name, value in fields.items():
        body[name] = value.astype(_FLOAT, copy=False).tobytes() if isinstance(value, np.ndarray) else value
    return msgpack.packb(body, use_bin_type=True)


def _type_name(value: object) -> str:
    return "bool" if isinstance(value, bool) else type(value).__name__


class Body:
    """A decoded message map, read field by field with exact types."""

    def __init__(self, data: dict[Any, Any]) -> None:
        self._data = data

    def get(self, name: str) -> Any:
        return self._data.get(name)

    def has(self, name: str) -> bool:
        return name in self._data

    def integer(self, name: str, low: int | None = None, high: int | None = None) -> int:
        value = self._data.get(name)
        if type(value) is not int:
            raise WireError(f"{name}: expected an integer but found {_type_name(value)} {value!r:.40}")
        if (low is not None and value < low) or (high is not None and value > high):
            bounds = f"{low if low is not None else '-inf'}..{high if high is not None else 'inf'}"
            raise WireError(f"{name}: expected an integer in {bounds} but found {value}")
        return value

    def number(self, name: str, low: float | None = None, high: float | None = None) -> float:
        """A finite float (an int is accepted and converted; a bool is not)."""
        value = self._data.get(name)
        if not isinstance(value, float | int) or isinstance(value, bool):
            raise WireError(f"{name}: expected a number but found {_type_name(value)} {value!r:.40}")
        number = float(value)
        if not math.isfinite(number):
            raise WireError(f"{name}: expected a finite number but found {number!r}")
        if (low is not None and number < low) or (high is not None and number > high):
            raise WireError(f"{name}: expected a number in [{low}, {high}] but found {number!r}")
        return number

    def flag(self, name: str) -> bool:
        value = self._data.get(name)
        if type(value) is not bool:
            raise WireError(f"{name}: expected true or false but found {_type_name(value)} {value!r:.40}")
        return value

    def text(self, name: str, max_length: int = 1024, choices: tuple[str, ...] | None = None) -> str:
        value = self._data.get(name)
        if type(value) is not str:
            raise WireError(f"{name}: expected a string but found {_type_name(value)} {value!r:.40}")
        if len(value) > max_length:
            raise WireError(f"{name}: expected at most {max_length} characters but found {len(value)}")
        if choices is not None and value not in choices:
            raise WireError(f"{name}: expected one of {', '.join(choices)} but found {value!r:.40}")
        return value

    def mapping(self, name: str) -> dict[str, Any]:
        value = self._data.get(name)
        if type(value) is not dict:
            raise WireError(f"{name}: expected a map but found {_type_name(value)} {value!r:.40}")
        return value

    def array(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A float64 array field of the given shape with finite entries."""
        raw = self._data.get(name)
        if type(raw) is not bytes:
            raise WireError(f"{name}: expected float64 bytes but found {_type_name(raw)}")
        flat = len(shape) == 1
        size = shape[0] if flat else math.prod(shape)
        if len(raw) != 8 * size:
            raise WireError(f"{name}: expected {8 * size} bytes (shape {shape}) but found {len(raw)}")
        array = np.frombuffer(raw, dtype=_FLOAT)
        finite = all(map(math.isfinite, array.tolist())) if size <= 32 else bool(np.isfinite(array).all())
        if not finite:
            raise WireError(f"{name}: expected finite numbers but found NaN or inf")
        return array if flat else array.reshape(shape)


def unpack(payload: bytes, kind: str) -> tuple[Header, Body]:
    """Decode the map, check version and kind, read the header. Any bytes either decode or raise
    :class:`WireError`."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError(f"expected at most {MAX_PAYLOAD_BYTES} bytes but found {len(payload)}")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # noqa: BLE001 - msgpack raises many unrelated types for garbage
        raise WireError(
            f"expected a msgpack message but found {len(payload)} undecodable bytes ({type(exc).__name__})"
        ) from None
    if type(data) is not dict:
        raise WireError(f"expected a msgpack map but found {_type_name(data)}")
    header = plain_header(data, kind)
    if header is not None:
        return header, Body(data)
    get = data.get
    version, found_kind = get("v"), get("k")
    if type(version) is not int or version != SCHEMA_VERSION or found_kind != kind:
        raise WireError(
            f"expected a {kind!r} message of schema {SCHEMA_VERSION} but found {found_kind!r:.40} of {version!r:.20}"
        )
    body = Body(data)
    body.integer("s", low=0)  # raises, saying how, unless the times are what is wrong
    body.integer("q", low=0)
    t, wall = get("t"), get("w")
    raise WireError(f"expected finite float times t and w but found {t!r:.40} and {wall!r:.40}")


def plain_header(data: dict[Any, Any], kind: str) -> Header | None:
    """The header of a decoded map of ``kind`` that passes every check of :func:`unpack` (schema, kind,
    sender and sequence number, finite times), or None for :func:`unpack` to say what is wrong."""
    get = data.get
    version, sender, seq, t, wall = get("v"), get("s"), get("q"), get("t"), get("w")
    if (
        type(version) is int
        and version == SCHEMA_VERSION
        and get("k") == kind
        and type(sender) is int
        and sender >= 0
        and type(seq) is int
        and seq >= 0
        and type(t) is float
        and type(wall) is float
        and math.isfinite(t)
        and math.isfinite(wall)
    ):
        return Header(sender, seq, t, wall)
    return None
