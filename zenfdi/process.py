"""What every process shell shares: stop signals, the fixed-rate deadline loop, the start handshake.

The loop of a process is: receive -> core step -> publish -> wait for the next deadline. Deadlines
are ``start_wall + k * period`` on the wall clock shared by every process of a run (one host, or
hosts kept in sync by NTP), so nothing drifts; a tick that starts a whole period late is counted as
missed and skipped, never silently absorbed.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from zenfdi import wire
from zenfdi.bus import Bus
from zenfdi.control import apply_control
from zenfdi.errors import RunError, WireError
from zenfdi.keys import Keys
from zenfdi.scenario import Scenario, scenario_from_yaml


class StopFlag:
    """Set by SIGINT/SIGTERM (or by the shell itself); ``wait`` sleeps but wakes at once when set."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = ""

    def set(self, reason: str) -> None:
        if not self._event.is_set():
            self.reason = reason
        self._event.set()

    def __bool__(self) -> bool:
        return self._event.is_set()

    def wait(self, seconds: float) -> bool:
        return self._event.wait(max(0.0, seconds))


def install_stop_signals(flag: StopFlag) -> None:
    def handler(signum: int, _frame: object) -> None:
        flag.set(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


@dataclass
class FixedRate:
    """Deadlines ``start + k * period``; :meth:`next_tick` sleeps until the next one that is not past."""

    start: float  # wall s of tick 0
    period: float  # s
    stop: StopFlag
    tick: int = -1
    missed: int = 0  # ticks skipped because they started a whole period late
    lateness: list[float] = field(default_factory=list)  # s between a deadline and its tick's start
    skips: list[tuple[int, int]] = field(default_factory=list)  # (tick run, ticks skipped before it)

    def next_tick(self) -> int | None:
        """Index of the tick to run now, or None when stopped while waiting."""
        target = self.tick + 1
        deadline = self.start + target * self.period
        if self.stop.wait(deadline - time.time()):
            return None
        now = time.time()
        behind = int(math.floor((now - deadline) / self.period))
        if behind > 0:
            self.missed += behind
            target += behind
            self.skips.append((target, behind))
        self.lateness.append(now - (self.start + target * self.period))
        self.tick = target
        return target


def fetch_scenario(bus: Bus, keys: Keys, wait: float, stop: StopFlag) -> Scenario:
    """Ask the orchestrator for the resolved scenario of the run (it may start after us)."""
    deadline = time.monotonic() + wait
    while not stop:
        payload = bus.fetch(keys.scenario, timeout=1.0)
        if payload is not None:
            try:
                body = wire.unpack_control(payload, "scenario")
                return scenario_from_yaml(body["yaml"])
            except (WireError, KeyError) as exc:
                raise RunError(f"scenario from the orchestrator: {exc}") from None
        if time.monotonic() >= deadline:
            raise RunError(f"no orchestrator answered on {keys.scenario} within {wait:.0f} s (is the run id right?)")
        stop.wait(0.2)
    raise RunError(f"stopped ({stop.reason}) while waiting for the scenario")


class OrchestratorWatch:
    """Sets the stop flag when the orchestrator's liveliness token goes away (it died or ended)."""

    def __init__(self, bus: Bus, keys: Keys, stop: StopFlag) -> None:
        self._watch = bus.watch_alive(keys.alive_orchestrator)
        self._stop = stop
        self.seen = False

    def check(self) -> None:
        for _key, alive in self._watch.drain():
            if alive:
                self.seen = True
            elif self.seen:
                self._stop.set("orchestrator gone")


def fixed_rate_loop(rate: FixedRate, last: int, step: Callable[[int], None], between: Callable[[], None]) -> list[float]:
    """The shell loop: wait for the next deadline, ``step(tick)``, then ``between()`` (control
    messages, stop checks), until tick ``last`` or the stop flag. Returns each step's CPU time in s."""
    cpu: list[float] = []
    while not rate.stop:
        tick = rate.next_tick()
        if tick is None or tick >= last:
            break
        begin = time.thread_time()
        step(tick)
        cpu.append(time.thread_time() - begin)
        between()
    return cpu


class Controls:
    """One subscription to every control key of the run (start, stop, fault, link): fewer callback
    threads per process, which matters with 51 processes on 2 cores. Junk is counted, never fatal."""

    def __init__(self, bus: Bus, keys: Keys, watch: OrchestratorWatch, flag: StopFlag, node) -> None:
        self.keys, self.watch, self.flag, self.node = keys, watch, flag, node
        self._subscription = bus.subscribe(keys.controls, depth=512)
        self._early: list[tuple[str, bytes]] = []  # fault/link messages that came before the start

    def wait_for_start(self, wait: float) -> float:
        """Block until the start message; returns the wall time of t = 0."""
        deadline = time.monotonic() + wait
        while not self.flag:
            for key, payload, _ in self._subscription.drain():
                if key != self.keys.start:
                    self._early.append((key, payload))
                    continue
                try:
                    start = float(wire.unpack_control(payload, "start")["start_wall"])
                except (WireError, KeyError, TypeError, ValueError) as exc:
                    self.node.drops.drop("control", str(exc))  # the orchestrator repeats the start
                    continue
                if math.isfinite(start):
                    return start
            self.watch.check()
            if time.monotonic() >= deadline:
                raise RunError(f"no start message within {wait:.0f} s")
            self.flag.wait(0.01)
        raise RunError(f"stopped ({self.flag.reason}) before the start")

    def drain(self) -> None:
        """Between steps: stop on a stop message or when the orchestrator is gone; apply faults and
        link changes to the node; count malformed control messages in ``node.drops``."""
        node = self.node
        samples = self._early + [(k, p) for k, p, _ in self._subscription.drain()]
        self._early = []
        for key, payload in samples:
            kind = key.rsplit("/", 1)[-1]
            try:
                if kind == "stop":
                    wire.unpack_control(payload, "stop")
                    self.flag.set("stop message")
                elif kind == "start":
                    wire.unpack_control(payload, "start")  # a repeat: only checked
                elif kind in ("fault", "link"):
                    apply_control(kind, payload, node)
            except WireError as exc:
                node.drops.drop("control", str(exc))
        self.watch.check()
