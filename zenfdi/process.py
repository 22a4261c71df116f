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
from zenfdi.control import apply_controls
from zenfdi.errors import RunError, WireError
from zenfdi.keys import Keys
from zenfdi.scenario import Scenario, scenario_from_yaml
from zenfdi.stats import DropCounter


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


def drain_starts(start_subscription, drops: DropCounter) -> None:
    """After the start, further start messages (repeats, or junk) are only counted when malformed."""
    for _key, payload, _ in start_subscription.drain():
        try:
            wire.unpack_control(payload, "start")
        except WireError as exc:
            drops.drop("control", str(exc))


def wait_for_start(bus_start_subscription, watch: OrchestratorWatch, stop: StopFlag, wait: float) -> float:
    """Block until the start message; returns the wall time of t = 0."""
    deadline = time.monotonic() + wait
    while not stop:
        for _key, payload, _ in bus_start_subscription.drain():
            try:
                body = wire.unpack_control(payload, "start")
                start = float(body["start_wall"])
            except (WireError, KeyError, TypeError, ValueError):
                continue  # a malformed start is ignored; the orchestrator repeats it
            if math.isfinite(start):
                return start
        watch.check()
        if time.monotonic() >= deadline:
            raise RunError(f"no start message within {wait:.0f} s")
        stop.wait(0.01)
    raise RunError(f"stopped ({stop.reason}) before the start")


def stopped_by_orchestrator(stop_subscription, watch: OrchestratorWatch, stop: StopFlag, drops: DropCounter) -> None:
    """Set ``stop`` on a stop message or when the orchestrator is gone; count malformed control messages."""
    for _key, payload, _ in stop_subscription.drain():
        try:
            wire.unpack_control(payload, "stop")
        except WireError as exc:
            drops.drop("control", str(exc))
            continue
        stop.set("stop message")
    watch.check()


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


@dataclass
class Controls:
    """The control subscriptions every process drains between steps."""

    start: object
    stop: object
    fault: object
    link: object | None
    watch: OrchestratorWatch
    flag: StopFlag

    @classmethod
    def declare(cls, bus: Bus, keys: Keys, watch: OrchestratorWatch, flag: StopFlag, links: bool) -> "Controls":
        return cls(
            start=bus.subscribe(keys.start, depth=8),
            stop=bus.subscribe(keys.stop, depth=8),
            fault=bus.subscribe(keys.fault_control, depth=64),
            link=bus.subscribe(keys.link_control, depth=256) if links else None,
            watch=watch,
            flag=flag,
        )

    def drain(self, node) -> None:
        stopped_by_orchestrator(self.stop, self.watch, self.flag, node.drops)
        drain_starts(self.start, node.drops)
        apply_controls(self.fault, self.link, node, node.drops)
