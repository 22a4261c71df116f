"""Zenoh endpoints as the CLI and the orchestrator handle them: checked, defaulted, a free port.

Zenoh reports a busy port or an unknown host only as a failure to open a session, which a process
started before its router must retry; so every endpoint is checked here first, and what can never
work fails at once with one line: a host that does not resolve, a listen port already in use. A
listen port 0 becomes a free port chosen here, so that the real one can be printed and handed to the
children.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from zenfdi.errors import RunError

DEFAULT_PORT = 7447
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
STREAM_PROTOCOLS = ("tcp", "tls", "ws")
DATAGRAM_PROTOCOLS = ("udp", "quic")


@dataclass(frozen=True)
class Endpoint:
    """``PROTO/HOST:PORT[#config]``; a Unix socket has a path instead of host and port."""

    proto: str
    host: str
    port: int | None
    suffix: str = ""  # Zenoh's endpoint metadata or configuration, kept as given

    def __str__(self) -> str:
        if self.port is None:
            return f"{self.proto}/{self.host}{self.suffix}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.proto}/{host}:{self.port}{self.suffix}"


def parse_endpoint(endpoint: str) -> Endpoint:
    proto, _, rest = endpoint.partition("/")
    if proto not in PROTOCOLS or not rest:
        raise RunError(f"endpoint: expected PROTO/ADDRESS such as tcp/127.0.0.1:7447 but found {endpoint!r}")
    cut = min((i for i in (rest.find("#"), rest.find("?")) if i >= 0), default=len(rest))
    address, suffix = rest[:cut], rest[cut:]
    if proto == "unixsock-stream":
        return Endpoint(proto, address, None, suffix)
    if address.startswith("["):
        host, _, port_text = address[1:].partition("]:")
    else:
        host, _, port_text = address.rpartition(":")
    if not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise RunError(f"endpoint: expected {proto}/HOST:PORT with a port in 0..65535 but found {endpoint!r}")
    return Endpoint(proto, host, int(port_text), suffix)


def check_endpoint(endpoint: str) -> str:
    parse_endpoint(endpoint)
    return endpoint


def _addresses(where: str, endpoint: Endpoint, kind: socket.SocketKind) -> list[tuple]:
    try:
        return socket.getaddrinfo(endpoint.host, endpoint.port, type=kind)
    except socket.gaierror as exc:
        raise RunError(
            f"{where} {endpoint}: expected a host name or address that resolves but {endpoint.host!r} "
            f"does not ({exc.strerror})"
        ) from None


def resolve_listen(endpoint: str, where: str = "--listen") -> str:
    """The endpoint to listen on, checked now: its host resolves, its port is free (port 0 becomes a
    free port picked here). Raises :class:`RunError` with one line otherwise."""
    parsed = parse_endpoint(endpoint)
    if parsed.port is None:
        return endpoint
    kind = socket.SOCK_STREAM if parsed.proto in STREAM_PROTOCOLS else socket.SOCK_DGRAM
    family, _, _, _, address = _addresses(where, parsed, kind)[0]
    with socket.socket(family, kind) as probe:
        if kind == socket.SOCK_STREAM:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a listener would: TIME_WAIT is no obstacle
        try:
            probe.bind(address)
        except OSError as exc:
            raise RunError(
                f"{where} {endpoint}: expected a free port on an address of this machine but found: {exc.strerror}"
            ) from None
        port = int(probe.getsockname()[1])
    return str(Endpoint(parsed.proto, parsed.host, port, parsed.suffix))


def check_connect(endpoint: str, where: str = "--connect") -> str:
    """The endpoint to connect to, checked now: its host resolves (a refused connection is not checked:
    the router may not be up yet, and the session retries)."""
    parsed = parse_endpoint(endpoint)
    if parsed.port is not None:
        kind = socket.SOCK_STREAM if parsed.proto in STREAM_PROTOCOLS else socket.SOCK_DGRAM
        _addresses(where, parsed, kind)
    return endpoint


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def loopback_endpoint() -> str:
    """A TCP endpoint on a free loopback port (the embedded default's router)."""
    return f"tcp/127.0.0.1:{free_port()}"


def reachable_from_here(endpoints: list[str]) -> list[str]:
    """Endpoints a local child can connect to: a wildcard listen address becomes loopback."""
    return [e.replace("0.0.0.0", "127.0.0.1") for e in endpoints]  # noqa: S104 - replacing it, not binding
