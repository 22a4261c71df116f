"""Zenoh endpoints as the CLI and the orchestrator handle them: checked, defaulted, a free port."""

from __future__ import annotations

import socket

from zenfdi.errors import RunError

DEFAULT_PORT = 7447
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")


def check_endpoint(endpoint: str) -> str:
    proto, _, rest = endpoint.partition("/")
    if proto not in PROTOCOLS or not rest:
        raise RunError(f"endpoint: expected PROTO/ADDRESS such as tcp/127.0.0.1:7447 but found {endpoint!r}")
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
