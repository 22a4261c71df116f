"""In-memory bus: the same interface as Zenoh, synchronous delivery, deterministic order.

One lock guards the routing tables, so shells running in threads (tests of the orchestrator's logic)
can share one bus; the lockstep runner uses it from one thread.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

from zenfdi.bus import Handler, drain_queue
from zenfdi.wire.keys import key_matches


class MemorySubscription:
    """A subscription of the memory bus: a bounded queue of the samples delivered to it."""

    def __init__(self, key_expr: str, depth: int) -> None:
        self.key_expr = key_expr
        self._samples: deque[tuple[str, bytes, float]] = deque(maxlen=depth)
        self._depth = depth
        self.overflowed = 0

    def deliver(self, key: str, payload: bytes, received: float) -> None:
        if len(self._samples) == self._depth:
            self.overflowed += 1
        self._samples.append((key, payload, received))

    def drain(self) -> list[tuple[str, bytes, float]]:
        return drain_queue(self._samples)


class MemoryHandler:
    """A subscription that hands each sample to its handler at once, in the publisher's thread."""

    def __init__(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        self.key_expr, self._handler = key_expr, handler

    def deliver(self, key: str, payload: bytes, received: float) -> None:
        self._handler(key, payload)


class MemoryAliveWatch:
    """A liveliness watch of the memory bus."""

    def __init__(self, key_expr: str) -> None:
        self.key_expr = key_expr
        self._events: deque[tuple[str, bool]] = deque()
        self._changed = threading.Event()

    def deliver(self, key: str, alive: bool) -> None:
        self._events.append((key, alive))
        self._changed.set()

    def drain(self) -> list[tuple[str, bool]]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def wait(self, timeout: float) -> bool:
        changed = self._changed.wait(max(0.0, timeout))
        self._changed.clear()
        return changed


class MemoryToken:
    """A liveliness token of the memory bus."""

    def __init__(self, bus: MemoryBus, key: str) -> None:
        self._bus, self.key = bus, key

    def undeclare(self) -> None:
        self._bus.set_alive(self.key, False)


class MemoryListener:
    def __init__(self, bus: MemoryBus, key_expr: str, handler: Handler) -> None:
        self._bus, self.key_expr, self.handler = bus, key_expr, handler

    def undeclare(self) -> None:
        self._bus.unlisten(self)


class MemoryBus:
    """``clock`` gives the receipt time stamped on samples (the lockstep runner passes its run time)."""

    def __init__(self, clock: Callable[[], float] = lambda: 0.0) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._subscriptions: list[MemorySubscription | MemoryHandler] = []
        self._watches: list[MemoryAliveWatch] = []
        self._alive: set[str] = set()
        self._handlers: dict[str, Callable[[bytes], bytes]] = {}
        self._routes: dict[str, list[MemorySubscription | MemoryHandler]] = {}  # key -> matching subscriptions
        self._listeners: list[MemoryListener] = []
        self._heard: dict[str, list[MemoryListener]] = {}  # key -> matching listeners
        self.published = 0
        self.zid = "1"  # what :meth:`session_id` answers (tests give each bus its own)

    def advertise(self, key: str, must_arrive: bool = False) -> None:
        return None  # delivery is synchronous and never dropped

    def publish(self, key: str, payload: bytes) -> None:
        self._send(key, payload, None)

    def publish_attached(self, key: str, payload: bytes, attachment: bytes) -> None:
        """Delivered to subscriptions (without the attachment) and to listeners (with it)."""
        self._send(key, payload, attachment)

    def _send(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        route = self._routes.get(key)
        if route is None:
            with self._lock:
                route = self._routes[key] = [s for s in self._subscriptions if key_matches(s.key_expr, key)]
        self.published += 1
        now = self._clock()
        for subscription in route:
            subscription.deliver(key, payload, now)
        if self._listeners:
            self._notify(key, payload, attachment, now)

    def _notify(self, key: str, payload: bytes, attachment: bytes | None, now: float) -> None:
        listeners = self._heard.get(key)
        if listeners is None:
            with self._lock:
                listeners = self._heard[key] = [h for h in self._listeners if key_matches(h.key_expr, key)]
        for listener in listeners:
            listener.handler(key, payload, attachment, now)

    def listen(self, key_expr: str, handler: Handler) -> MemoryListener:
        listener = MemoryListener(self, key_expr, handler)
        with self._lock:
            self._listeners.append(listener)
            self._heard = {}
        return listener

    def unlisten(self, listener: MemoryListener) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)
                self._heard = {}

    def session_id(self) -> str:
        return self.zid

    def subscribe(self, key_expr: str, depth: int = 64, stamped: bool = True) -> MemorySubscription:
        """Every sample is stamped with the bus clock at its (synchronous) delivery, ``stamped`` or not."""
        subscription = MemorySubscription(key_expr, depth)
        with self._lock:
            self._subscriptions.append(subscription)
            self._routes = {}
        return subscription

    def handle(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        with self._lock:
            self._subscriptions.append(MemoryHandler(key_expr, handler))
            self._routes = {}

    def declare_alive(self, key: str) -> MemoryToken:
        self.set_alive(key, True)
        return MemoryToken(self, key)

    def set_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            if (key in self._alive) == alive:
                return
            (self._alive.add if alive else self._alive.discard)(key)
            watches = [w for w in self._watches if key_matches(w.key_expr, key)]
        for watch in watches:
            watch.deliver(key, alive)

    def watch_alive(self, key_expr: str) -> MemoryAliveWatch:
        watch = MemoryAliveWatch(key_expr)
        with self._lock:
            for key in sorted(self._alive):
                if key_matches(key_expr, key):
                    watch.deliver(key, True)
            self._watches.append(watch)
        return watch

    def fetch(self, key: str, timeout: float, payload: bytes | None = None) -> bytes | None:
        handler = self._handlers.get(key)
        return handler(payload or b"") if handler is not None else None

    def answer(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        with self._lock:
            self._handlers[key] = handler

    def close(self) -> None:
        with self._lock:
            self._subscriptions.clear()
            self._routes = {}
            self._watches.clear()
            self._listeners.clear()
            self._heard = {}
