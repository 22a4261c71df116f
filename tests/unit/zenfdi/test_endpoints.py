"""Endpoints that can never work fail at once with one line; port 0 becomes a real free port."""

from __future__ import annotations

import socket

import pytest

from zenfdi.endpoints import check_connect, parse_endpoint, resolve_listen
from zenfdi.errors import RunError


def test_endpoints_parse_with_ipv6_and_zenoh_metadata():
    assert str(parse_endpoint("tcp/[::1]:7447")) == "tcp/[::1]:7447"
    parsed = parse_endpoint("tcp/127.0.0.1:7447#iface=lo")
    assert (parsed.host, parsed.port, parsed.suffix) == ("127.0.0.1", 7447, "#iface=lo")
    for bad in ("tcp127.0.0.1:7447", "carrier-pigeon/x:1", "tcp/127.0.0.1", "tcp/127.0.0.1:70000", "tcp/:7447"):
        with pytest.raises(RunError, match="expected"):
            parse_endpoint(bad)


def test_a_busy_listen_port_is_refused_naming_the_endpoint():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        with pytest.raises(RunError, match=r"--listen tcp/127\.0\.0\.1:\d+: expected a free port .* in use"):
            resolve_listen(endpoint)


def test_port_0_becomes_a_free_port_that_can_be_bound():
    endpoint = resolve_listen("tcp/127.0.0.1:0")
    port = parse_endpoint(endpoint).port
    assert port and port > 0
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", port))


def test_a_host_that_does_not_resolve_is_refused_at_once():
    for check, where in ((resolve_listen, "--listen"), (check_connect, "--connect")):
        with pytest.raises(RunError, match=rf"^{where} tcp/nowhere\.invalid:7447: expected a host .* resolves"):
            check("tcp/nowhere.invalid:7447")
    assert check_connect("tcp/127.0.0.1:1") == "tcp/127.0.0.1:1"  # refused now, but a router may come up
