"""Where the view's messages go: an MCAP file written as the run goes, or the live WebSocket server.

Each outlet holds its own Foxglove SDK context with one raw channel per :class:`.channels.ChannelSpec`;
the view encodes a message once and hands the same bytes to every outlet.

- :class:`McapOutlet` streams into ``run.mcap``: zstd chunks of about 1 MB, so the memory held is a
  chunk's whatever the length of the run; the index and summary are written on close.
- :class:`LiveServer` is a Foxglove WebSocket server (subprotocol ``foxglove.sdk.v1``). The run's
  thread only appends to a bounded queue (messages beyond :data:`LIVE_QUEUE` are dropped and counted);
  a daemon thread hands them to the server, whose per-client outbox is bounded too (the SDK drops a
  slow client's oldest messages). A slow or absent viewer therefore never blocks the run.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from zenfdi.errors import RunError
from zenfdi.orchestrator.foxglove.channels import ChannelSpec

log = logging.getLogger(__name__)

CHUNK_BYTES = 1 << 20  # B of uncompressed messages per MCAP chunk
LIVE_QUEUE = 20_000  # messages waiting for the live server's thread, at most
LIVE_BACKLOG = 2_048  # messages the SDK holds per viewer before it drops that viewer's oldest
LIVE_PERIOD = 0.02  # s between the live thread's passes


Log = Callable[[bytes, int], None]  # (message, log time ns)


class Outlet:
    """Something messages are logged to."""

    def logger(self, topic: str) -> Log:
        """The function that logs a message on ``topic``."""
        raise NotImplementedError


def _channels(context: foxglove.Context, specs: Sequence[ChannelSpec]) -> dict[str, foxglove.Channel]:
    return {
        spec.topic: foxglove.Channel(spec.topic, schema=spec.schema, message_encoding=spec.encoding, context=context)
        for spec in specs
    }


class McapOutlet(Outlet):
    """``run.mcap``, streamed."""

    def __init__(self, path: Path, specs: Sequence[ChannelSpec]) -> None:
        self.path = Path(path)
        self.context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd, chunk_size=CHUNK_BYTES, compression_threads=0, profile=""
        )
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = foxglove.open_mcap(
                str(self.path), allow_overwrite=True, context=self.context, writer_options=options
            )
        except OSError as exc:
            raise RunError(f"{self.path}: cannot write the recording ({exc.strerror or exc})") from None
        self.channels = _channels(self.context, specs)

    def logger(self, topic: str) -> Log:
        return self.channels[topic].base.log  # the SDK's own (no checks of the message's type)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self.writer.write_metadata(name, values)

    def attach(self, name: str, media_type: str, data: bytes, ns: int) -> None:
        self.writer.attach(log_time=ns, create_time=ns, name=name, media_type=media_type, data=data)

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
        self.writer.close()


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host defaults to loopback."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise RunError(f"--live: expected [HOST:]PORT with a port in 0..65535 but found {text!r}")
    return host, int(port)


class LiveServer(Outlet):
    """A Foxglove WebSocket server with the run's channels, fed through a bounded queue."""

    def __init__(self, specs: Sequence[ChannelSpec], host: str = "127.0.0.1", port: int = 0, name: str = "zenfdi"):
        self.context = foxglove.Context()
        self.channels = _channels(self.context, specs)
        try:
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self.context,
                capabilities=[foxglove.Capability.Time],
                message_backlog_size=LIVE_BACKLOG,
            )
        except RuntimeError as exc:  # the SDK's FoxgloveError: address in use, unknown host, ...
            raise RunError(f"--live: cannot listen on {host}:{port} ({exc})") from None
        self.host, self.port = host, self.server.port
        self._queue: deque[tuple[str, bytes, int]] = deque()
        self.queued = 0
        self.dropped = 0  # messages the run offered while the queue was full
        self._latest = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="zenfdi-live", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def log(self, topic: str, data: bytes, ns: int) -> None:
        if len(self._queue) >= LIVE_QUEUE:
            self.dropped += 1
            return
        self._queue.append((topic, data, ns))
        self.queued += 1

    def logger(self, topic: str) -> Log:
        return lambda data, ns: self.log(topic, data, ns)

    def _serve(self) -> None:
        queue, channels = self._queue, self.channels
        while True:
            stopping = self._stop.is_set()
            latest = 0
            while queue:
                topic, data, ns = queue.popleft()
                channels[topic].log(data, log_time=ns)
                latest = max(latest, ns)
            if latest > self._latest:
                self._latest = latest
                self.server.broadcast_time(latest)
            if stopping:
                return
            self._stop.wait(LIVE_PERIOD)

    def close(self, linger: float = 0.0) -> None:
        """Send what is queued, keep serving ``linger`` s (for a viewer to catch the end), then stop."""
        if linger > 0:
            time.sleep(linger)
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.server.stop()
        if self.dropped:
            log.warning("live view: %d of %d messages dropped (queue full)", self.dropped, self.queued + self.dropped)


def start_live(stack: contextlib.ExitStack, address: str | None, robots: int) -> LiveServer | None:
    """The live server of ``--live [HOST:]PORT`` for a run of ``robots`` (None without it), stopped
    with ``stack``; prints where it listens (port 0: a free port, the one printed)."""
    if address is None:
        return None
    from zenfdi.orchestrator.foxglove.channels import channel_specs

    host, port = parse_address(address)
    server = LiveServer(channel_specs(robots), host, port)
    stack.callback(server.close)
    print(f"live view: {server.url} (Foxglove or Lichtblick: open a Foxglove WebSocket connection)", flush=True)
    if host not in ("127.0.0.1", "::1", "localhost"):
        log.warning("the live view on %s is open, unauthenticated, to anyone who can reach it", server.url)
    return server
