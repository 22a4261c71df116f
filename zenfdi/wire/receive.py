"""Decode or drop: what every receiver does with the samples it drains from a subscription.

A sample that does not decode (wrong kind, sender, shape, a non-finite number, ...) is counted in the
receiver's :class:`~zenfdi.stats.DropCounter` under a label, with the reason, and skipped: a bad
message never stops a process.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from zenfdi.errors import WireError
from zenfdi.stats import DropCounter
from zenfdi.wire.messages import Expect, Message, decode

M = TypeVar("M", bound=Message)
Sample = tuple[str, bytes, float]  # key, payload, receipt wall time s (Subscription.drain)


def decode_or_drop(kind: type[M], payload: bytes, expect: Expect, drops: DropCounter, label: str) -> M | None:
    """The message, or None with the reason counted under ``label``."""
    try:
        return decode(kind, payload, expect)
    except WireError as exc:
        drops.reject(label, exc)
        return None


def decoded(
    kind: type[M],
    samples: Iterable[Sample],
    expect: Expect | Callable[[str], Expect],
    drops: DropCounter,
    label: str,
    check: Callable[[str, M], None] | None = None,
) -> Iterator[tuple[str, M, float]]:
    """(key, message, receipt time) of each sample that decodes as ``kind`` (``expect``: what is known
    before decoding, or how to know it from the key) and passes ``check`` (which raises a
    :class:`WireError`); the others are counted under ``label`` and skipped."""
    for key, payload, received in samples:
        try:
            message = decode(kind, payload, expect(key) if callable(expect) else expect)
            if check is not None:
                check(key, message)
        except WireError as exc:
            drops.reject(label, exc)
            continue
        yield key, message, received
