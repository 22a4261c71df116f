"""One small transport interface, two implementations (httpx-style transports).

- :class:`zenfdi.bus.memory.MemoryBus`: in one process, synchronous delivery, deterministic order,
  safe to share between threads; used by the lockstep runner and by tests.
- :class:`zenfdi.bus.zenoh_bus.ZenohBus`: a Zenoh session; the only module that imports ``zenoh``.

Every process shell and the orchestrator take a :class:`Bus`; only the CLI decides which one.
Receiving is pull-based so that a fixed-rate loop decides when to look: a subscription keeps up to
``depth`` samples (oldest dropped first, counted in ``overflowed``) and :meth:`Subscription.drain`
returns and forgets them.
A subscription is ``stamped`` when each sample's receipt time matters (link latency, emulated delays):
on Zenoh a callback then stamps every sample as it arrives, which costs a Python thread wake-up and
the GIL per sample; an unstamped one leaves the samples queued inside Zenoh until the drain, whose
time they get.

For peers that are not zenfdi processes (ROS 2 nodes over rmw_zenoh) a sample may carry an
*attachment* (bytes beside the payload): :meth:`Bus.publish_attached` sends one, :meth:`Bus.listen`
hands each sample with its attachment to a handler as it arrives, and :meth:`Bus.session_id` is the
id by which such peers name this process.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Protocol, TypeVar

T = TypeVar("T")


def drain_queue(samples: deque[T]) -> list[T]:
    """Take every item of ``samples``, oldest first; safe while another thread appends (each
    ``popleft`` is atomic, and what arrives meanwhile is taken too or left for the next drain)."""
    out = []
    popleft = samples.popleft
    while samples:
        out.append(popleft())
    return out


class Subscription(Protocol):
    """Samples of one key expression, kept until drained."""

    overflowed: int  # samples this subscription received and let go unread, its queue being full

    def drain(self) -> list[tuple[str, bytes, float]]:
        """Samples received since the last drain, oldest first: (key, payload, receipt wall time s)."""
        ...


class AliveWatch(Protocol):
    """Liveliness changes of the tokens matching one key expression."""

    def drain(self) -> list[tuple[str, bool]]:
        """Liveliness changes since the last drain: (token key, alive). Tokens alive at declaration come first."""
        ...

    def wait(self, timeout: float) -> bool:
        """Block until a change arrives or ``timeout`` s pass; True if one arrived."""
        ...


class AliveToken(Protocol):
    """A declared liveliness token; gone when undeclared or when its process dies."""

    def undeclare(self) -> None: ...


Handler = Callable[[str, bytes, bytes | None, float], None]  # (key, payload, attachment, receipt wall time s)


class Listener(Protocol):
    def undeclare(self) -> None: ...


class Bus(Protocol):
    """The transport interface every node, shell and the orchestrator use: publish, subscribe,
    liveliness tokens and watches, fetch and answer (a query and its queryable)."""

    def advertise(self, key: str, must_arrive: bool = False) -> None:
        """Declare in advance a key this process will publish on (before the run starts, so that no
        declaration traffic lands in the fixed-rate loop). ``must_arrive``: block rather than drop
        under congestion (alarms, final statistics)."""
        ...

    def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, depth: int = 64, stamped: bool = True) -> Subscription:
        """Samples on ``key_expr``, at most ``depth`` held; ``stamped``: each with its own receipt time
        (else the time of the drain)."""
        ...

    def handle(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Call ``handler(key, payload)`` for every sample on ``key_expr`` as it arrives, on a bus thread
        (the publisher's own thread on the memory bus): for a few small messages that must be answered
        at once, by a publication of the handler's (recovery: docs/recovery.md)."""
        ...

    def declare_alive(self, key: str) -> AliveToken: ...

    def watch_alive(self, key_expr: str) -> AliveWatch: ...

    def fetch(self, key: str, timeout: float, payload: bytes | None = None) -> bytes | None:
        """Query ``key`` once (with ``payload``); the first answer, or None if nobody answered within ``timeout`` s."""
        ...

    def answer(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        """Answer every query on ``key`` with ``handler(query payload)`` (called on a bus thread)."""
        ...

    def publish_attached(self, key: str, payload: bytes, attachment: bytes) -> None:
        """Publish ``payload`` on ``key`` with ``attachment`` (advertised like :meth:`publish`)."""
        ...

    def listen(self, key_expr: str, handler: Handler) -> Listener:
        """Call ``handler`` with every sample on ``key_expr`` as it arrives (on a bus thread; it must not
        raise and should be quick)."""
        ...

    def session_id(self) -> str:
        """This session's id as Zenoh prints it (32 hex digits at most, no leading zero)."""
        ...

    def close(self) -> None: ...
