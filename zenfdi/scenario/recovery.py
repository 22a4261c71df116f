"""``agents.recovery``: a receiver asks a sender again for a Y it missed (docs/recovery.md)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from zenfdi.scenario.base import MAX_DELAY, Strict

MAX_HISTORY = 1_000  # Y an agent keeps to serve again: beyond it the cache outlives any useful slack
MAX_TICKS_PER_REQUEST = 64  # ticks one request may name (the wire format's bound too)


class Recovery(Strict):
    """Each agent keeps its last ``history`` published Y and serves them to its out-neighbours; a
    receiver that misses a Y it will still need asks its sender again, at most ``max_requests``
    requests a tick (one per in-neighbour, naming at most ``max_ticks`` ticks each)."""

    enabled: bool = False
    history: int = Field(default=32, ge=1, le=MAX_HISTORY)  # Y kept by each sender
    max_requests: int = Field(default=4, ge=1, le=1_000)  # requests an agent sends per tick, all links
    max_ticks: int = Field(default=8, ge=1, le=MAX_TICKS_PER_REQUEST)  # ticks named by one request
    # s after its publication before a Y not held counts as missing; None: the link's configured delay
    # plus its jitter bound plus one agent period (an unbounded jitter: three times its scale)
    wait: float | None = Field(default=None, ge=0.0, le=MAX_DELAY)
    # s added to a derived max_age (thresholds.max_age: auto) so that a lost Y can be asked for again
    # and come back before its tick: "auto", one retransmission on the slowest link (its wait, both
    # legs' delay, jitter and reordering, one period); 0: none, only the lag window's slack is used
    slack: Literal["auto"] | Annotated[float, Field(ge=0.0, le=MAX_DELAY)] = 0.0


def two_way(arcs: list[tuple[int, int]] | set[tuple[int, int]], sender: int, receiver: int) -> bool:
    """Whether recovery on the link ``sender`` -> ``receiver`` rides the Y themselves: the receiver's
    requests inside its own Y, the sender's answers inside its Y, which needs the arc both ways (the
    sender listens to the receiver's Y too). Else it uses the keys ``ask`` and ``resend`` of the pair."""
    return (receiver, sender) in arcs and (sender, receiver) in arcs
