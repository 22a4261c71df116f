"""The accommodation layer of a batch of agents, shared by the lockstep runner (every robot) and the agent
node (its own robot): it holds each observer's vote book, its view of the team, its robot's fault
estimator, and the thresholds and formation slots that follow from them, and it rewrites the core's
inputs and outputs around :func:`agents.core.agent_step`.

Per tick, for observer row b (robot ``observers[b]``):

- :meth:`Accommodator.own_y` before the step: the measured y the observer uses (compensated: relative
  to the nominal input);
- :meth:`Accommodator.after_step` after it: write the own vote row from the alarms, decide exclusions
  (:func:`.decision.decide`), switch views, step the estimator, and return the commands to send
  (an excluded or halted robot stands still; a compensating one subtracts its estimate).

A switch changes the thresholds table from its tick on (:func:`.reduced.reduced_block`, with the error
bound that held before it) and the formation slots (:func:`.slots.reassign`). Views are computed once
per (team, switch tick) and shared by the observers that switch together; they are made as soon as a
quorum has fixed the switch tick, during the commit lag, so that the switch itself costs no time: on
the emulator an agent busy at the switch misses ticks whose new commands the plant never applies
while every observer integrates them (docs/accommodation.md, "on the emulator").
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from zenfdi.agents.accommodation import compensation as comp
from zenfdi.agents.accommodation.decision import (
    NONE,
    DecisionParams,
    VoteBook,
    decide,
    merge,
    quorum_reached,
    switch_ticks,
    write_own_row,
)
from zenfdi.agents.accommodation.reduced import (
    ErrorBound,
    reduced_adjacency,
    reduced_block,
    starting_bound,
    strongly_connected,
)
from zenfdi.agents.accommodation.slots import SlotReference, reassign
from zenfdi.agents.tasks import Reference, TaskReference
from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.agents.thresholds.tables import every_tick
from zenfdi.network import LinkModel, cut_windows
from zenfdi.scenario import Scenario
from zenfdi.seeding import Stream, generator
from zenfdi.stats import AccommodationEvent, AccommodationKind

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    """What the accommodation did: ``kind`` is exclude, halt, compensate (estimator started) or settled (frozen)."""

    t: float
    observer: int  # 1-based robot whose agent did it
    kind: AccommodationKind
    robot: int  # 1-based robot it is about
    value: tuple[float, ...] = ()


@dataclass
class View:
    """A team composition from a switch tick on, shared by every observer that switched to it."""

    members: np.ndarray  # (N,) bool
    tick: int
    bound: ErrorBound
    block: np.ndarray  # (T - tick, N, N) m
    stage_positions: np.ndarray  # (S, N, 2) m
    inflated: np.ndarray | None = None  # the block with a compensated robot's eta bound, computed when needed


@dataclass
class Accommodator:
    """The accommodation state of a batch of observers (see the module docstring)."""

    scenario: Scenario
    observers: tuple[int, ...]  # 0-based robots of the batch rows
    age: AgeBound
    table: np.ndarray  # (T, B, N) m, every tick of the run: the thresholds the core uses, rewritten at switches
    reference: SlotReference
    decision: DecisionParams
    estimator: comp.EstimatorParams
    books: list[VoteBook]
    members: np.ndarray  # (B, N) bool: each observer's team
    views: list[View]
    halted: np.ndarray  # (B,) bool
    estimators: list[comp.EstimatorState]
    compensated_columns: list[set[int]]  # per row, the robots whose columns use the inflated bound
    events: list[Event] = field(default_factory=list)
    _views: dict[tuple[tuple[bool, ...], int], View] = field(default_factory=dict)

    @classmethod
    def create(
        cls, scenario: Scenario, observers: Sequence[int], table: np.ndarray, age: AgeBound, base: Reference
    ) -> Accommodator:
        """``table`` (T, B, N) m: the batch's thresholds as the run starts; ``base`` the task's reference
        (a :class:`TaskReference`, as :meth:`AgentParams.from_scenario` makes it)."""
        if not isinstance(base, TaskReference):
            raise TypeError(f"expected the task's TaskReference but found {type(base).__name__}")  # internal
        count, rows = scenario.robots.count, len(observers)
        full = every_tick(table, scenario.ticks + 1).copy()
        everyone = np.ones(count, bool)
        start = View(
            members=everyone,
            tick=0,
            bound=starting_bound(scenario),
            block=np.zeros((0, count, count)),
            stage_positions=base.stage_positions,
        )
        estimator = comp.EstimatorParams.from_scenario(scenario)
        return cls(
            scenario=scenario,
            observers=tuple(observers),
            age=age,
            table=full,
            reference=SlotReference.of(base, rows),
            decision=DecisionParams.from_scenario(scenario),
            estimator=estimator,
            books=[VoteBook.empty(count) for _ in range(rows)],
            members=np.ones((rows, count), bool),
            views=[start] * rows,
            halted=np.zeros(rows, bool),
            estimators=[comp.EstimatorState.idle(estimator.window) for _ in range(rows)],
            compensated_columns=[set() for _ in range(rows)],
        )

    def reported(self, robot: int) -> list[AccommodationEvent]:
        """What robot (1-based)'s agent did, in time order, as its final statistics report it to the
        orchestrator (the events a run's accommodation is scored on, whichever runner drove it)."""
        return [
            AccommodationEvent(t=e.t, observer=e.observer, kind=e.kind, robot=e.robot, value=list(map(float, e.value)))
            for e in self.events
            if e.observer == robot
        ]

    # --- inputs of the core ----------------------------------------------------------------------

    def own_y(self, measured: np.ndarray) -> np.ndarray:
        """(B, 2) m: each observer's own measured y as its observer takes it."""
        return np.array([comp.own_y(measured[b], self.estimators[b]) for b in range(len(self.observers))])

    def excluded_by(self, row: int) -> np.ndarray:
        """(N,) bool: the robots observer ``row`` has excluded."""
        return ~self.members[row]

    # --- votes -----------------------------------------------------------------------------------

    def votes_due(self, tick: int) -> bool:
        return tick % self.decision.vote_every == 0

    def outgoing(self, row: int, tick: int) -> VoteBook:
        """The vote message observer ``row`` sends at ``tick``: its book."""
        return self.books[row]

    def receive_votes(self, row: int, book: VoteBook) -> None:
        self.books[row] = merge(self.books[row], book, self.observers[row], ~self.members[row])

    # --- after the core's step -------------------------------------------------------------------

    def after_step(self, tick: int, active: np.ndarray, measured: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Votes, decisions, switches and estimators at ``tick``; ``active`` (B, N) bool the alarms after the
        step, ``measured`` (B, 2) m each robot's measured y, ``commands`` (B, 2) m/s the core's; returns the
        commands to send (B, 2)."""
        t = tick * self.scenario.agent_dt
        out = commands.copy()
        mode = self.scenario.accommodation
        for b, robot in enumerate(self.observers):
            estimator = self.estimators[b]
            frozen_from = estimator.frozen if estimator.frozen >= 0 else NONE
            book = write_own_row(self.books[b], robot, active[b], tick, frozen_from, estimator.gave_up)
            self.books[b] = book
            members = self.members[b]
            if not members[robot] or self.halted[b]:
                out[b] = 0.0
                continue
            if mode.excludes:
                due = switch_ticks(book, self.decision, members)
                leaving = decide(book, self.decision, members, active[b], tick, due)
                if leaving.any():
                    self._switch(b, leaving, tick, t)
                    if not self.members[b, robot] or self.halted[b]:
                        out[b] = 0.0
                        continue
                else:
                    self._prepare(b, tick, due)
            if mode.compensates:
                out[b] = self._compensate(b, robot, tick, t, active[b], measured[b], commands[b])
            self._inflate_compensated(b, tick)
        return out

    def _compensate(
        self, b: int, robot: int, tick: int, t: float, active: np.ndarray, measured: np.ndarray, nominal: np.ndarray
    ) -> np.ndarray:
        state = self.estimators[b]
        book = self.books[b]
        if not state.active:
            own_held = book.since[robot, robot] >= 0 and tick - book.since[robot, robot] >= self.decision.hold
            if own_held or quorum_reached(book, self.decision, self.members[b], robot):
                state = comp.start(state, measured, tick)
                self.events.append(Event(t, robot + 1, "compensate", robot + 1))
        sent = comp.command(nominal, state)
        was_frozen = state.frozen >= 0
        state = comp.step(state, self.estimator, measured, tick)
        if state.frozen >= 0 and not was_frozen:
            self.events.append(Event(t, robot + 1, "settled", robot + 1, tuple(float(v) for v in state.phi)))
        self.estimators[b] = state
        return sent

    def _inflate_compensated(self, b: int, tick: int) -> None:
        """Columns of robots that say they compensate (frozen) switch to the inflated eta bound."""
        book = self.books[b]
        claimed = {int(k) for k in np.flatnonzero((book.compensated >= 0) & self.members[b])}
        new = claimed - self.compensated_columns[b]
        if not new:
            return
        view = self.views[b]
        inflated = self._inflated(view)
        start = max(tick, view.tick)
        for k in new:
            self.table[start:, b, k] = inflated[start - view.tick :, self.observers[b], k]
            self.compensated_columns[b].add(k)

    def _inflated(self, view: View) -> np.ndarray:
        if view.inflated is None:
            plant = self.scenario.plant
            eta = plant.model_uncertainty + self.estimator.error_bound(plant.measurement_noise, plant.model_uncertainty)
            view.inflated = reduced_block(
                self.scenario, view.members, view.bound.y0, view.tick, len(self.table), self.age, model_uncertainty=eta
            )
        return view.inflated

    def _switch(self, b: int, leaving: np.ndarray, tick: int, t: float) -> None:
        robot = self.observers[b]
        members = self.members[b] & ~leaving
        gone = [int(k) + 1 for k in np.flatnonzero(leaving)]
        if not strongly_connected(reduced_adjacency(self.scenario.adjacency(), members)):
            self.halted[b] = True
            log.warning(
                "robot %d: excluding robot(s) %s would leave a graph that is not strongly connected; "
                "the observers could no longer converge, so robot %d halts",
                robot + 1,
                gone,
                robot + 1,
            )
            for k in gone:
                self.events.append(Event(t, robot + 1, "halt", k))
            return
        view = self._view(self.views[b], members, tick, t)
        self.members[b] = members
        self.views[b] = view
        self.table[tick:, b] = view.block[:, robot]
        self.compensated_columns[b] = set()
        self.reference = self.reference.with_row(b, view.stage_positions)
        for k in gone:
            self.events.append(Event(t, robot + 1, "exclude", k, (view.bound.y0,)))

    def _prepare(self, b: int, tick: int, due: np.ndarray) -> None:
        """The views of the switches a quorum has already fixed for a later tick (one robot leaving each;
        ``due`` the book's :func:`switch_ticks` this tick): made now, in the commit lag, and found by
        :meth:`_view` at the switch."""
        members = self.members[b]
        for k in np.flatnonzero((due > tick) & members):
            remaining = members.copy()
            remaining[k] = False
            switch = int(due[k])
            if (tuple(bool(v) for v in remaining), switch) in self._views:
                continue  # prepared on an earlier tick of the commit lag
            if strongly_connected(reduced_adjacency(self.scenario.adjacency(), remaining)):
                self._view(self.views[b], remaining, switch, switch * self.scenario.agent_dt)

    def _view(self, before: View, members: np.ndarray, tick: int, t: float) -> View:
        key = (tuple(bool(v) for v in members), tick)
        view = self._views.get(key)
        if view is None:
            y0 = before.bound.at(t, members)
            view = View(
                members=members,
                tick=tick,
                bound=ErrorBound.of(self.scenario, members, y0, t),
                block=reduced_block(self.scenario, members, y0, tick, len(self.table), self.age),
                stage_positions=reassign(self.scenario.task, before.stage_positions, members),
            )
            self._views[key] = view
        return view


def vote_links(scenario: Scenario, robot: int) -> dict[int, LinkModel]:
    """The link models of the vote messages robot (1-based) receives, by in-neighbour: the Y links'
    settings and cuts, their own random streams."""
    network, seed = scenario.network, scenario.seed
    return {
        j: LinkModel(
            j,
            robot,
            network.settings(j, robot),
            cut_windows(network, j, robot),
            generator(seed, Stream.VOTES, j, robot),
        )
        for j in scenario.in_neighbours(robot)
    }
