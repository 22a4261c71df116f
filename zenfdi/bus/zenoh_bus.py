"""The Zenoh bus: the one module that imports ``zenoh``.

Topology everywhere (embedded default, docker-compose): one router, every process a client of it;
across hosts, one router per host, the others connected to the orchestrator's. Since Zenoh 1.9 a
router does not relay between peers, and only clients can be policed by the router's access
control, so robots are clients.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import zenoh

from zenfdi.bus import Handler, drain_queue
from zenfdi.bus.connection import Login, Tls
from zenfdi.errors import RunError

log = logging.getLogger(__name__)

# Zenoh runs its work on tokio runtimes, by default six threads per process (app, acc, tx, net and two
# rx); ZENOH_RUNTIME, read once when a process's first session starts them, can hand them all to one.
ONE_THREAD_RUNTIME = (
    "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app))"
)


def use_one_runtime_thread() -> None:
    """Run this process's Zenoh on one worker thread (unless the user set ZENOH_RUNTIME), before its
    first session: for the robots' and the plant's clients, which handle a few hundred small messages a
    second each, so that with many of them on few cores the hand-offs between six threads do not cost
    more than the work (measured: docs/performance.md, "Constants measured"). Not for a router: it
    forwards on its rx threads, and a message with congestion control BLOCK bound for a dead link holds
    its thread until Zenoh gives up on that link, so with one thread every other link would stall too
    (docs/zenoh.md, "Threads")."""
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_RUNTIME)


CLOSE_WITHIN_S = 5.0  # s a process waits for its session to close before it exits anyway
QUEUE_CAPACITY = 10_000  # samples a queued subscription holds before its session's delivery blocks


def zenoh_config(
    mode: str = "client",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    lease_ms: int | None = 3000,
    namespace: str | None = None,
    *,
    base: Path | None = None,
    users_file: Path | None = None,
    login: Login | None = None,
    tls: Tls | None = None,
) -> zenoh.Config:
    """The one place that builds Zenoh configs: scouting off, explicit endpoints.

    ``lease_ms`` set on a process makes a frozen process visible to others after about that long (the
    lease must be set on the process that may freeze, see docs/zenoh.md). A killed process is seen at
    once whatever the lease (its socket closes); 1 s leases expired spuriously with 51 processes on
    2 cores, hence 3 s. Shared memory is off: first used by a message over 3 KB, it stalled every
    process of a 50-robot run for about 0.9 s. Multicast and gossip scouting are off, so that no
    process discovers another behind its router's back (where no access control sees their traffic).

    Security (all optional): ``base`` is a router config written by ``zenfdi acl`` (access control,
    the router's id) to start from, ``users_file`` the usrpwd dictionary a router checks its clients
    against, ``login`` the user and password this process presents (a client, or a router that
    connects to another), ``tls`` the CA and this process's certificate.
    """
    if mode not in ("client", "peer", "router"):
        raise RunError(f"zenoh mode: expected client, peer or router but found {mode!r}")
    conf = _load(base) if base is not None else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if namespace:
        conf.insert_json5("namespace", json.dumps(namespace))
    if users_file is not None:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users_file)))
    if login is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(login.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(login.password))
    if tls is not None:
        _insert_tls(conf, mode, tls)
    return conf


def _load(path: Path) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise RunError(
            f"{path}: expected a Zenoh config (JSON5) but Zenoh said: {str(exc).splitlines()[0][:200]}"
        ) from None


def _insert_tls(conf: zenoh.Config, mode: str, tls: Tls) -> None:
    """A router listens with its certificate and presents it when it connects; a client with a
    certificate presents it (``enable_mtls``). Whether a router requires its clients' certificates
    is in its ``base`` config."""
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tls.ca)))
    if tls.cert is None or tls.key is None:
        return
    if mode == "router":
        conf.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(tls.cert)))
        conf.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(tls.key)))
    else:
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(tls.cert)))
    conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(tls.key)))


PERMANENT_OPEN_ERRORS = (  # what zenoh.open reports for a failure no retry can mend
    "Can not create a new TCP listener",
    "Can not create a new UDP listener",
    "failed to lookup address",
    "Address already in use",
)


def open_session(
    conf: zenoh.Config, wait: float = 10.0, describe: str = "", stopped: Callable[[], bool] | None = None
) -> zenoh.Session:
    """``zenoh.open`` retried for up to ``wait`` s (a client started before its router fails at once),
    but not when the failure is permanent (a listen port in use, a host that does not resolve), and
    not after ``stopped()`` turns true (Ctrl-C while waiting for the router: ``KeyboardInterrupt``).

    Zenoh's own logs stay off unless ``RUST_LOG`` asks for them (they go to stdout); e.g.
    ``RUST_LOG=warn,zenoh::net::routing::interceptor=trace`` on a router shows every message its
    access control denies, which it otherwise drops without a word."""
    if "RUST_LOG" in os.environ:
        zenoh.init_log_from_env_or("error")
    deadline = time.monotonic() + wait
    waited = False
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError as exc:
            text = str(exc)
            first = text.splitlines()[0].split(" at /", 1)[0][:160]
            if any(marker in text for marker in PERMANENT_OPEN_ERRORS):
                raise RunError(f"zenoh: could not open a session {describe}: {first}") from None
            if not waited:
                log.info("zenoh: no session %syet (%s); trying again for up to %.0f s", describe, first, wait)
                waited = True
            if time.monotonic() >= deadline:
                hint = "is the router up, and does it know these credentials and certificates?"
                raise RunError(
                    f"zenoh: could not open a session {describe}within {wait:.0f} s: {first} ({hint})"
                ) from None
            for _ in range(10):  # 0.1 s, in steps short enough for Ctrl-C to be felt at once
                if stopped is not None and stopped():
                    raise KeyboardInterrupt from None
                time.sleep(0.01)


class ZenohSubscription:
    """Keeps up to ``depth`` samples (oldest dropped) with their receipt wall time, stamped by a callback.

    The callback runs in the Zenoh thread that received the sample (``indirect=False``) instead of
    zenoh-python's default hop to a Python thread of its own: it only appends to a deque, and the hop
    cost a thread wake-up per sample (docs/zenoh.md, "Threads"). The session's other work waits
    meanwhile for the GIL, as long as the main thread keeps it between two of its calls into Zenoh (which
    release it)."""

    def __init__(self, session: zenoh.Session, key_expr: str, depth: int) -> None:
        self._samples: deque[tuple[str, bytes, float]] = deque(maxlen=depth)
        self._depth = depth
        self.overflowed = 0  # oldest samples pushed out unread (a flood): counted, as the deque drops silently
        callback = zenoh.handlers.Callback(self._on_sample, indirect=False)
        self._subscriber = session.declare_subscriber(key_expr, callback)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(self._samples) == self._depth:
            self.overflowed += 1
        self._samples.append((str(sample.key_expr), sample.payload.to_bytes(), time.time()))

    def drain(self) -> list[tuple[str, bytes, float]]:
        return drain_queue(self._samples)


class QueuedSubscription:
    """Samples queued inside Zenoh until drained, without a Python callback per sample; each gets the
    drain's wall time, and a drain returns the newest ``depth``. The queue is a FIFO channel of
    :data:`QUEUE_CAPACITY` samples at least (it takes memory only as it fills): Zenoh's ring channel,
    which would drop the oldest by itself, leaks in zenoh-python 1.10.2 (docs/zenoh.md); a FIFO
    channel blocks the session's delivery once full, which only a process that stopped draining for
    that many samples would see."""

    def __init__(self, session: zenoh.Session, key_expr: str, depth: int) -> None:
        self._depth = depth
        self.overflowed = 0  # drained but beyond the newest ``depth``: let go unread
        self._subscriber = session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(max(depth, QUEUE_CAPACITY)))

    def drain(self) -> list[tuple[str, bytes, float]]:
        now = time.time()
        receive = self._subscriber.try_recv
        samples: deque[zenoh.Sample] = deque(maxlen=self._depth)
        taken = 0
        while (sample := receive()) is not None:
            samples.append(sample)
            taken += 1
        self.overflowed += taken - len(samples)
        return [(str(sample.key_expr), sample.payload.to_bytes(), now) for sample in samples]


class ZenohAliveWatch:
    """A liveliness watch on a Zenoh session (a liveliness subscriber with history)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._events: deque[tuple[str, bool]] = deque()
        self._changed = threading.Event()
        self._subscriber = session.liveliness().declare_subscriber(key_expr, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._events.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))
        self._changed.set()

    def wait(self, timeout: float) -> bool:
        """Block until a change arrives (or ``timeout`` s); True if one did."""
        changed = self._changed.wait(max(0.0, timeout))
        self._changed.clear()
        return changed

    def drain(self) -> list[tuple[str, bool]]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out


class ZenohListener:
    """Hands every sample (key, payload, attachment, receipt time) to a handler in the Zenoh thread that
    received it, like :class:`ZenohSubscription`'s callback."""

    def __init__(self, session: zenoh.Session, key_expr: str, handler: Handler) -> None:
        self._handler = handler
        self._subscriber = session.declare_subscriber(
            key_expr, zenoh.handlers.Callback(self._on_sample, indirect=False)
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        self._handler(
            str(sample.key_expr),
            sample.payload.to_bytes(),
            None if attachment is None else attachment.to_bytes(),
            time.time(),
        )

    def undeclare(self) -> None:
        self._subscriber.undeclare()


class ZenohBus:
    """The bus on one Zenoh session: declared publishers, subscribers, liveliness and queryables."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._queryables: list[zenoh.Queryable] = []
        self._handlers: list[zenoh.Subscriber] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._closing = False

    @classmethod
    def open(
        cls, conf: zenoh.Config, wait: float = 10.0, describe: str = "", stopped: Callable[[], bool] | None = None
    ) -> ZenohBus:
        return cls(open_session(conf, wait, describe, stopped))

    def advertise(self, key: str, must_arrive: bool = False) -> None:
        if key not in self._publishers:
            congestion = zenoh.CongestionControl.BLOCK if must_arrive else zenoh.CongestionControl.DROP
            self._publishers[key] = self.session.declare_publisher(key, congestion_control=congestion)

    def publish(self, key: str, payload: bytes) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            self.advertise(key)
            publisher = self._publishers[key]
        publisher.put(payload)

    def publish_attached(self, key: str, payload: bytes, attachment: bytes) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            self.advertise(key)
            publisher = self._publishers[key]
        publisher.put(payload, attachment=attachment)

    def listen(self, key_expr: str, handler: Handler) -> ZenohListener:
        return ZenohListener(self.session, key_expr, handler)

    def session_id(self) -> str:
        return str(self.session.zid())

    def subscribe(self, key_expr: str, depth: int = 64, stamped: bool = True) -> ZenohSubscription | QueuedSubscription:
        if stamped:
            return ZenohSubscription(self.session, key_expr, depth)
        return QueuedSubscription(self.session, key_expr, depth)

    def handle(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """The handler runs in the Zenoh thread that received the sample (``indirect=False``), as the
        stamped subscriptions' callback does; what it publishes must be advertised beforehand."""

        def on_sample(sample: zenoh.Sample) -> None:
            handler(str(sample.key_expr), sample.payload.to_bytes())

        self._handlers.append(
            self.session.declare_subscriber(key_expr, zenoh.handlers.Callback(on_sample, indirect=False))
        )

    def declare_alive(self, key: str) -> zenoh.LivelinessToken:
        return self.session.liveliness().declare_token(key)

    def watch_alive(self, key_expr: str) -> ZenohAliveWatch:
        return ZenohAliveWatch(self.session, key_expr)

    def fetch(self, key: str, timeout: float, payload: bytes | None = None) -> bytes | None:
        for reply in self.session.get(key, timeout=timeout, payload=payload):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def answer(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        def on_query(query: zenoh.Query) -> None:
            request = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(key, handler(request))

        self._queryables.append(self.session.declare_queryable(key, on_query))

    def close(self, timeout: float = CLOSE_WITHIN_S) -> None:
        """Close the session, waiting at most ``timeout`` s: closing says goodbye to every peer, and a
        peer behind a cut link never answers (the process then exits without waiting for it). A second
        call does nothing."""
        if self._closing:
            return
        self._closing = True
        closed = threading.Event()

        def close_session() -> None:
            self.session.close()
            closed.set()

        begin = time.monotonic()
        threading.Thread(target=close_session, name="zenoh-close", daemon=True).start()
        if closed.wait(timeout):
            log.debug("zenoh: session closed in %.3f s", time.monotonic() - begin)
        else:
            log.warning("zenoh: the session did not close within %.0f s (a peer out of reach?); leaving it", timeout)

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
