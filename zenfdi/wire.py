"""Wire format: msgpack maps with a schema version, sender, sequence number and sender run time.

Vectors travel as raw little-endian float64 bytes inside a msgpack binary field. Decoding checks
everything a key promises (kind, sender range, vector length, finiteness) and raises
:class:`WireError` with what was expected and what was found; callers drop and count.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

from zenfdi.errors import WireError

SCHEMA_VERSION = 1
_FLOAT = np.dtype("<f8")


def pack(kind: str, sender: int, seq: int, t: float, wall: float, **fields: Any) -> bytes:
    """Encode one message; numpy arrays become float64 bytes (use :func:`array_field` to read them)."""
    body = {"v": SCHEMA_VERSION, "k": kind, "s": sender, "q": seq, "t": float(t), "w": float(wall)}
    for name, value in fields.items():
        body[name] = value.astype(_FLOAT, copy=False).tobytes() if isinstance(value, np.ndarray) else value
    return msgpack.packb(body, use_bin_type=True)


def unpack(payload: bytes, kind: str, senders: range | None = None) -> dict[str, Any]:
    """Decode and check the header of a message expected to be of ``kind``."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for garbage  # noqa: BLE001
        raise WireError(f"expected a msgpack message but found {len(payload)} undecodable bytes ({type(exc).__name__})") from None
    if type(body) is not dict:
        raise WireError(f"expected a msgpack map but found {type(body).__name__}")
    if body.get("v") != SCHEMA_VERSION or body.get("k") != kind:
        raise WireError(f"expected a {kind!r} message of schema {SCHEMA_VERSION} but found {body.get('k')!r} of {body.get('v')!r}")
    sender, seq, t, wall = body.get("s"), body.get("q"), body.get("t"), body.get("w")
    if type(sender) is not int or (senders is not None and sender not in senders):
        expected = f"a sender in {senders.start}..{senders.stop - 1}" if senders is not None else "an integer sender"
        raise WireError(f"expected {expected} but found {sender!r}")
    if type(seq) is not int or seq < 0:
        raise WireError(f"expected a non-negative sequence number but found {seq!r}")
    if type(t) is not float or type(wall) is not float or not (math.isfinite(t) and math.isfinite(wall)):
        raise WireError(f"expected finite float times t and w but found {t!r} and {wall!r}")
    return body


def array_field(body: dict[str, Any], name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Read a float64 array field of the given shape; reject wrong sizes and NaN/inf."""
    raw = body.get(name)
    if type(raw) is not bytes:
        raise WireError(f"{name}: expected float64 bytes but found {type(raw).__name__}")
    size = math.prod(shape)
    if len(raw) != 8 * size:
        raise WireError(f"{name}: expected {8 * size} bytes (shape {shape}) but found {len(raw)}")
    array = np.frombuffer(raw, dtype=_FLOAT)
    finite = all(map(math.isfinite, array.tolist())) if size <= 32 else bool(np.isfinite(array).all())
    if not finite:
        raise WireError(f"{name}: expected finite numbers but found NaN or inf")
    return array.reshape(shape)


def plain_field(body: dict[str, Any], name: str, kind: type | tuple[type, ...]) -> Any:
    value = body.get(name)
    wants_bool = kind is bool or (isinstance(kind, tuple) and bool in kind)
    if not isinstance(value, kind) or (isinstance(value, bool) and not wants_bool):  # bool is an int in Python
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise WireError(f"{name}: expected {names} but found {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise WireError(f"{name}: expected a finite number but found {value!r}")
    return value


def pack_control(kind: str, **fields: Any) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "k": kind, **fields}, use_bin_type=True)


def unpack_control(payload: bytes, kind: str) -> dict[str, Any]:
    """Control messages carry no sender/seq header: just version and kind."""
    try:
        body = msgpack.unpackb(payload, raw=False)
    except Exception as exc:  # noqa: BLE001
        raise WireError(f"expected a msgpack control message but found undecodable bytes ({type(exc).__name__})") from None
    if not isinstance(body, dict) or body.get("v") != SCHEMA_VERSION or body.get("k") != kind:
        found = body.get("k") if isinstance(body, dict) else type(body).__name__
        raise WireError(f"expected a {kind!r} control message of schema {SCHEMA_VERSION} but found {found!r}")
    return body
