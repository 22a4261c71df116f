"""Hosts for multi-host tests: Linux network namespaces on one virtual switch.

:class:`Lan` makes one namespace per host (``zf9<pid>-<host>``), each with an ``eth0`` on a bridge
that lives in a namespace of its own (nothing is added to the machine's own network namespace),
addresses ``10.78.0.<k>/24``, and ``/etc/netns/<namespace>/hosts`` naming every host, which
``ip netns exec`` puts in place of ``/etc/hosts``. Leaving the ``with`` block — normally or by an
exception — kills what still runs inside (by PID, as the kernel lists them per namespace), deletes
the namespaces (which deletes their veth ends) and their ``/etc/netns`` folders. Leftovers of a
session that died (SIGKILL cannot be trapped) are removed at the next start: their tag holds the PID
of the test session that made them, which is no longer alive.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

from tests.support.processes import pid_alive, wait_until

PREFIX = "zf9"
NETNS_ETC = Path("/etc/netns")
SUBNET = "10.78.0"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=check)


def unavailable() -> str:
    """Why namespaces cannot be made here ("" when they can)."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "network namespaces need root (CI runs the tests as root)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    probe = f"{PREFIX}{os.getpid()}-probe"
    made = _ip("netns", "add", probe, check=False)
    _ip("netns", "del", probe, check=False)
    if made.returncode != 0:
        return f"ip netns add failed: {made.stderr.strip()}"
    return ""


def _namespaces() -> list[str]:
    listed = _ip("netns", "list", check=False).stdout.splitlines()
    return [line.split()[0] for line in listed if line.strip()]


def remove_namespace(name: str) -> None:
    """Kill what runs in namespace ``name`` (TERM, then KILL), delete it and its /etc/netns folder."""
    if name in _namespaces():
        pids = [int(p) for p in _ip("netns", "pids", name, check=False).stdout.split()]
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for pid in pids:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            if wait_until(lambda: not any(pid_alive(p) for p in pids), 2.0):
                break
        _ip("netns", "del", name, check=False)
    shutil.rmtree(NETNS_ETC / name, ignore_errors=True)


def remove_stale() -> list[str]:
    """Namespaces (and /etc/netns folders) of test sessions that are no longer alive."""
    pattern = re.compile(rf"^{PREFIX}(\d+)-")
    folders = [p.name for p in NETNS_ETC.iterdir()] if NETNS_ETC.is_dir() else []
    stale = []
    for name in sorted(set(_namespaces()) | set(folders)):
        match = pattern.match(name)
        if match and not pid_alive(int(match.group(1))):
            remove_namespace(name)
            stale.append(name)
    return stale


class Lan:
    """``hosts`` (names) on one switch; ``aliases``: more names for a host in every hosts file."""

    def __init__(self, hosts: list[str], aliases: dict[str, list[str]] | None = None) -> None:
        self.tag = f"{PREFIX}{os.getpid()}"
        self.hosts = list(hosts)
        self.aliases = aliases or {}
        self.switch = f"{self.tag}-lan"
        self.made: list[str] = []

    def namespace(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{self.hosts.index(host) + 1}"

    def exec(self, host: str) -> list[str]:
        """The command prefix that runs a program on ``host``."""
        return ["ip", "netns", "exec", self.namespace(host)]

    def cut(self, host: str) -> None:
        """Unplug ``host`` from the switch (its processes keep running, its packets go nowhere)."""
        _ip("-n", self.namespace(host), "link", "set", "eth0", "down")

    def __enter__(self) -> Lan:
        remove_stale()
        try:
            self._make()
        except BaseException:
            self.close()
            raise
        return self

    def _make(self) -> None:
        _ip("netns", "add", self.switch)
        self.made.append(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        names = "".join(f"{self.address(h)} {' '.join([h, *self.aliases.get(h, [])])}\n" for h in self.hosts)
        for index, host in enumerate(self.hosts):
            ns = self.namespace(host)
            _ip("netns", "add", ns)
            self.made.append(ns)
            port = f"p{index}"
            _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            (NETNS_ETC / ns).mkdir(parents=True, exist_ok=True)
            (NETNS_ETC / ns / "hosts").write_text(f"127.0.0.1 localhost\n{names}")

    def close(self) -> None:
        for name in reversed(self.made):
            remove_namespace(name)
        self.made = []

    def __exit__(self, *exc: object) -> None:
        self.close()
