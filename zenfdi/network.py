"""Network impairment of one directed link j -> i, applied at the receiver i (pure: no clock, no bus).

Every receiver of a fan-out has its own model per incoming link, seeded per link, so each sees its
own drops and delays. Times are run times in s. A message offered at time a is dropped (link down,
partition, absent switching arc, Bernoulli or Gilbert-Elliott loss) or released at
``a + delay + jitter (+ reorder_delay)``, possibly twice (duplication).
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zenfdi.scenario import LinkSettings, Network
from zenfdi.seeding import Stream, generator


def link_rng(seed: int, source: int, target: int) -> np.random.Generator:
    """The link's own random stream: loss, jitter, duplication and reordering draws of j -> i."""
    return generator(seed, Stream.LINK, source, target)


def cut_windows(network: Network, source: int, target: int) -> list[tuple[float, float]]:
    """[start, end) windows in which j -> i delivers nothing: down windows, partitions, and the
    complement of a switching arc's presence."""
    inf = float("inf")
    windows = [
        (d.start, d.end if d.end is not None else inf) for d in network.down if (d.source, d.target) == (source, target)
    ]
    for partition in network.partitions:
        side = {r: g for g, group in enumerate(partition.groups) for r in group}
        if source in side and target in side and side[source] != side[target]:
            windows.append((partition.start, partition.end if partition.end is not None else inf))
    for switching in network.switching:
        if tuple(switching.arc) == (source, target):
            edges = [0.0] + [x for a, b in sorted(switching.present) for x in (a, b)] + [inf]
            windows += [(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b > a]
    return windows


@dataclass
class LinkCounters:
    """What a link model did to the messages offered to it."""

    offered: int = 0
    dropped_cut: int = 0  # down, partition, absent arc
    dropped_loss: int = 0  # Bernoulli or burst
    duplicated: int = 0
    released: int = 0


@dataclass
class LinkModel:
    """The emulated link j -> i at its receiver: delay, jitter, loss, duplication, reordering, cuts."""

    source: int
    target: int
    settings: LinkSettings
    cuts: list[tuple[float, float]]
    rng: np.random.Generator
    bad: bool = False  # Gilbert-Elliott state
    counters: LinkCounters = field(default_factory=LinkCounters)
    _pending: list[tuple[float, int, Any]] = field(default_factory=list)
    _order: itertools.count[int] = field(default_factory=itertools.count)

    @classmethod
    def for_link(cls, network: Network, seed: int, source: int, target: int) -> LinkModel:
        settings, cuts = network.settings(source, target), cut_windows(network, source, target)
        return cls(source, target, settings, cuts, link_rng(seed, source, target))

    ideal: bool = field(init=False)  # no cuts and no impairment: offer() skips every draw

    def __post_init__(self) -> None:
        self.ideal = not self.cuts and not self.settings.impaired()

    def connected(self, t: float) -> bool:
        return not any(a <= t < b for a, b in self.cuts)

    def offer(self, payload: Any, arrival: float) -> None:
        self.counters.offered += 1
        if self.ideal:  # the common case costs nothing more than a heap push
            heapq.heappush(self._pending, (arrival, next(self._order), payload))
            return
        if not self.connected(arrival):
            self.counters.dropped_cut += 1
            return
        s = self.settings
        loss = s.loss
        if s.burst is not None:
            flip = s.burst.p_bad_to_good if self.bad else s.burst.p_good_to_bad
            if self.rng.random() < flip:
                self.bad = not self.bad
            loss = 1.0 - (1.0 - loss) * (1.0 - (s.burst.loss_bad if self.bad else s.burst.loss_good))
        if loss and self.rng.random() < loss:
            self.counters.dropped_loss += 1
            return
        release = arrival + s.delay + self._jitter()
        if s.reorder and self.rng.random() < s.reorder:
            release += s.reorder_delay
        self._push(release, payload)
        if s.duplicate and self.rng.random() < s.duplicate:
            self.counters.duplicated += 1
            self._push(release + self._jitter(), payload)

    def _jitter(self) -> float:
        j = self.settings.jitter
        if j.kind == "none" or j.scale == 0.0:
            return 0.0
        if j.kind == "uniform":
            return float(self.rng.random() * j.scale)
        if j.kind == "exponential":
            return float(self.rng.exponential(j.scale))
        return float(abs(self.rng.normal(0.0, j.scale)))

    def _push(self, release: float, payload: Any) -> None:
        heapq.heappush(self._pending, (release, next(self._order), payload))

    def release(self, now: float) -> list[tuple[float, Any]]:
        """Messages due by ``now``: (release time, what was offered), in release order."""
        pending, due = self._pending, now + 1e-12
        if not pending or pending[0][0] > due:
            return []
        out = []
        while pending and pending[0][0] <= due:
            release, _, payload = heapq.heappop(pending)
            out.append((release, payload))
        self.counters.released += len(out)
        return out

    def change(self, settings: LinkSettings) -> None:
        """A runtime link change: new settings from now on (messages in flight keep theirs)."""
        self.settings = settings
        self.ideal = not self.cuts and not settings.impaired()
