"""What every process shell shares: the stop flag, the fixed-rate deadline loop, the start handshake,
the control subscription and the watch on the orchestrator.

The loop of a process is: receive -> core step -> publish -> wait for the next deadline. Deadlines
are ``start_wall + k * period`` on the wall clock shared by every process of a run (one host, or
hosts kept in sync by NTP), so nothing drifts; a tick that starts a whole period late is counted as
missed and skipped, never silently absorbed.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType

from zenfdi.bus import Bus
from zenfdi.errors import RunError, WireError
from zenfdi.injection import Injectable, apply_change
from zenfdi.plausibility import drained
from zenfdi.scenario import Scenario, scenario_from_yaml
from zenfdi.stats import DropCounter, LoopTiming, Quantiles
from zenfdi.wire.keys import Keys
from zenfdi.wire.messages import Expect, FaultChange, LinkChange, ScenarioAnswer, Start, Stop, decode
from zenfdi.wire.receive import decode_or_drop

log = logging.getLogger(__name__)

# s between looks at the bus while a process waits for the handshake or the start: each look decodes
# what came and repeats the handshake when due, so looking often costs CPU in a large team while it
# waits (docs/performance.md, "Constants measured"); the start comes 0.5 s before t = 0, so a look
# every 50 ms is soon enough
WAITING_POLL_S = 0.05

# Before the start every agent repeats its Y_i(0) and the plant the poses of t = 0, for the processes
# that subscribe after the first copy went out. Repeats that every receiver decodes and drops slow
# the start, and a slower start means more repeats (docs/performance.md, "Constants measured"), so
# in a large team they are spaced out.
HANDSHAKE_EVERY_S = 0.1  # s between repeats in a small team
HANDSHAKE_REPEATS_PER_S = 500  # Y repeats a second of the whole team at most (and as many poses), up to the cap
HANDSHAKE_EVERY_MAX_S = 1.0  # s, the longest a process joining late may wait for a repeat


def handshake_every(count: int) -> float:
    """s between repeats of a process's initial messages before the start, in a team of ``count``
    robots: 0.1 s up to 50 robots, then as long as the team's Y repeats stay at 500 a second and the
    plant's pose repeats too (0.4 s at 200 robots), at most 1 s (above 500 robots, N of each a second)."""
    return min(HANDSHAKE_EVERY_MAX_S, max(HANDSHAKE_EVERY_S, count / HANDSHAKE_REPEATS_PER_S))


SLEEP_SLICE_S = 0.1  # s, the longest a fixed-rate loop sleeps before it looks at its stop flag again


class StopFlag:
    """Set by SIGINT/SIGTERM (or by the shell itself); ``wait`` sleeps but wakes at once when set,
    ``sleep`` (the fixed-rate loops') wakes within :data:`SLEEP_SLICE_S`."""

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

    def sleep(self, seconds: float) -> bool:
        """Like :meth:`wait`, but by plain timed sleeps of at most :data:`SLEEP_SLICE_S` each, the flag
        looked at between them: a set flag is seen within a slice instead of at once. For the fixed-rate
        loops, which wait once a period: a timed sleep costs this machine's kernel about 65 us of CPU,
        an event's timed wait about 120 (docs/performance.md, "Waiting for the next period")."""
        end = time.monotonic() + max(0.0, seconds)  # NaN: no wait, as for ``wait``
        while not self._event.is_set():
            left = end - time.monotonic()
            if not left > 0.0:
                return False
            time.sleep(min(left, SLEEP_SLICE_S))
        return True


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
USER_STOPS = tuple(sig.name for sig in STOP_SIGNALS)  # a StopFlag's reason when the user stopped the process


def _noted(_signum: int, _frame: FrameType | None) -> None:
    """The Python-level handler of a stop signal: nothing (the wakeup pipe carries it)."""


def install_stop_signals(flag: StopFlag) -> None:
    """SIGINT and SIGTERM set ``flag`` (call from the main thread), every time, however busy the process.

    The flag is not set by a Python signal handler: that handler runs in the main thread between two
    bytecodes, possibly inside ``flag.wait`` while it holds the event's (non-reentrant) lock, and setting
    the event there would wait for that lock for ever. Instead the C-level handler writes the signal's
    number into a pipe (:func:`signal.set_wakeup_fd`, async-signal-safe) and a thread of its own reads it
    and sets the flag."""
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    wanted = {int(s) for s in STOP_SIGNALS}

    def watch() -> None:
        while True:
            try:
                numbers = os.read(read_end, 64)
            except OSError:
                return
            if not numbers:
                return
            for number in numbers:
                if number in wanted:
                    flag.set(signal.Signals(number).name)

    threading.Thread(target=watch, name="stop-signals", daemon=True).start()
    signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    for sig in STOP_SIGNALS:
        signal.signal(sig, _noted)


@dataclass
class FixedRate:
    """Deadlines ``start + k * period``; :meth:`next_tick` sleeps until the next one that is not past."""

    start: float  # wall s of tick 0
    period: float  # s
    stop: StopFlag
    clock: Callable[[], float] = time.time
    tick: int = -1
    missed: int = 0  # ticks skipped because they started a whole period late
    lateness: Quantiles = field(default_factory=Quantiles)  # s between a deadline and its tick's start
    skips: list[tuple[int, int]] = field(default_factory=list)  # (tick run, ticks skipped before it)

    def next_tick(self) -> int | None:
        """Index of the tick to run now, or None when stopped while waiting."""
        target = self.tick + 1
        deadline = self.start + target * self.period
        if self.stop.sleep(deadline - self.clock()):
            return None
        now = self.clock()
        behind = math.floor((now - deadline) / self.period)
        if behind > 0:
            self.missed += behind
            target += behind
            self.skips.append((target, behind))
        self.lateness.add(now - (self.start + target * self.period))
        self.tick = target
        return target


def fixed_rate_loop(rate: FixedRate, last: int, step: Callable[[int], None], between: Callable[[], None]) -> Quantiles:
    """The shell loop: wait for the next deadline, ``step(tick)``, then ``between()`` (control
    messages, stop checks), until tick ``last`` or the stop flag. Returns the steps' CPU times in s."""
    cpu = Quantiles()
    while not rate.stop:
        tick = rate.next_tick()
        if tick is None or tick >= last:
            break
        begin = time.thread_time()
        step(tick)
        cpu.add(time.thread_time() - begin)
        between()
    return cpu


def loop_timing(rate: FixedRate, cpu: Quantiles, stop: StopFlag) -> LoopTiming:
    """The figures of a finished fixed-rate loop, for the final statistics."""
    return LoopTiming(
        scheduled=rate.tick + 1,
        missed=rate.missed,
        skips=[list(skip) for skip in rate.skips[:50]],
        lateness_s=rate.lateness.summary(),
        cpu_per_step_s=cpu.summary(),
        cpu_process_s=time.process_time(),
        stopped_by=stop.reason or "end of run",
    )


def fetch_scenario(bus: Bus, keys: Keys, wait: float, stop: StopFlag) -> Scenario:
    """Ask the orchestrator for the resolved scenario of the run (it may start after us)."""
    deadline = time.monotonic() + wait
    while not stop:
        payload = bus.fetch(keys.scenario, timeout=1.0)
        if payload is not None:
            try:
                answer = decode(ScenarioAnswer, payload, Expect.process(0))
                return scenario_from_yaml(answer.yaml)
            except WireError as exc:
                raise RunError(f"scenario from the orchestrator: {exc}") from None
        if time.monotonic() >= deadline:
            raise RunError(f"no orchestrator answered on {keys.scenario} within {wait:.0f} s (is the run id right?)")
        stop.wait(0.2)
    raise RunError(f"stopped ({stop.reason}) while waiting for the scenario")


class OrchestratorWatch:
    """Sets the stop flag when the orchestrator's liveliness token goes away (it died or ended) and stays
    away ``grace`` s until the start, at once after it (:meth:`started`).

    Before the start a process waits for the orchestrator as long as for anything else (its ``--wait``):
    while 200 processes started on 2 busy cores (load 70), clients' sessions to the router dropped and
    came back, the token gone and back 0.2-9.6 s later (median 4.5 s) for 71 of the 200 agents, and at
    times longer; stopping at once ended such runs before their start."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        stop: StopFlag,
        grace: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._watch = bus.watch_alive(keys.alive_orchestrator)
        self._stop = stop
        self.seen = False
        self.grace, self._clock = grace, clock
        self._gone_since: float | None = None

    def started(self) -> None:
        """From now on a lost orchestrator stops this process at once."""
        self.grace = 0.0

    def check(self) -> None:
        for _key, alive in self._watch.drain():
            if alive:
                self.seen = True
                if self._gone_since is not None:
                    log.info("the orchestrator's token is back after %.1f s", self._clock() - self._gone_since)
                self._gone_since = None
            elif self.seen and self._gone_since is None:
                self._gone_since = self._clock()
        if self._gone_since is not None and self._clock() - self._gone_since >= self.grace:
            self._stop.set("orchestrator gone")


class Controls:
    """One subscription to every control key of the run (start, stop, fault, link): fewer callback
    threads per process, which matters with 51 processes on 2 cores. Junk is counted, never fatal."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        count: int,
        watch: OrchestratorWatch,
        flag: StopFlag,
        node: Injectable,
        drops: DropCounter,
    ) -> None:
        self.keys, self.watch, self.flag, self.node, self.drops = keys, watch, flag, node, drops
        self._expect = Expect.process(count)
        self._subscription = bus.subscribe(keys.controls, depth=512, stamped=False)
        self._early: list[tuple[str, bytes]] = []  # fault/link messages that came before the start

    def wait_for_start(self, wait: float, between: Callable[[], object] | None = None) -> float:
        """Block until the start message, calling ``between()`` every few ms meanwhile (the handshake's
        repeats); returns the wall time of t = 0."""
        deadline = time.monotonic() + wait
        while not self.flag:
            if between is not None:
                between()
            for key, payload, _ in drained(self._subscription, "control", self.drops):
                if key != self.keys.start:
                    self._early.append((key, payload))
                    continue
                start = decode_or_drop(Start, payload, self._expect, self.drops, "control")
                if start is None:
                    continue  # the orchestrator repeats the start
                self.watch.started()
                return start.start_wall
            self.watch.check()
            if time.monotonic() >= deadline:
                raise RunError(f"no start message within {wait:.0f} s")
            self.flag.wait(WAITING_POLL_S)
        raise RunError(f"stopped ({self.flag.reason}) before the start")

    def drain(self) -> None:
        """Between steps: stop on a stop message or when the orchestrator is gone; apply faults and
        link changes to the node; count malformed control messages."""
        samples = self._early + [(k, p) for k, p, _ in drained(self._subscription, "control", self.drops)]
        self._early = []
        for key, payload in samples:
            kind = key.rsplit("/", 1)[-1]
            try:
                if kind == "stop":
                    decode(Stop, payload, self._expect)
                    self.flag.set("stop message")
                elif kind == "start":
                    decode(Start, payload, self._expect)  # a repeat: only checked
                elif kind == "fault":
                    apply_change(decode(FaultChange, payload, self._expect), self.node)
                elif kind == "link":
                    apply_change(decode(LinkChange, payload, self._expect), self.node)
            except WireError as exc:
                self.drops.drop("control", str(exc))
                log.debug("control message on %s dropped: %s", key, exc)
        self.watch.check()
