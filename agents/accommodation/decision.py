"""The team decision to exclude a robot, as a pure state machine (docs/accommodation.md, "the team decision").

Each agent keeps a :class:`VoteBook`: for every observer v of the team (the origin), the newest row of
v's flags it knows: ``since[v, k]``, the tick from which v has flagged robot k without a break (-1: no
flag), as of tick ``stamp[v]``; ``compensated[v]``, the tick from which v says it compensates its own
fault, and ``gave_up[v]`` the tick from which it says it cannot (-1: neither). An agent writes its own
row each tick (:func:`write_own_row`), sends its whole book to its out-neighbours every ``vote_every``
ticks, and merges what it receives (:func:`merge`): per origin, the row with the newer stamp, never a
row about itself from someone else. So a row travels the graph hop by hop, as the Y do.

Robot k is excluded at observer i at tick n (:func:`decide`) when

1. a quorum q of the observers other than k still in the team have each held a flag on k for
   ``hold`` s, as their rows say; with c_v = since[v, k] + hold the tick v's hold completed, the switch
   tick is s* = (q-th smallest c_v) + commit_lag (+ grace with ``both``, unless the flags were raised
   after k said it compensates); every agent holding the same rows computes the same s*;
2. n >= s*; and
3. observer i's own alarm on k is up at n (own evidence). No row, forged or not, can make an agent
   whose own threshold holds exclude a healthy robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zenfdi.scenario import Scenario

NONE = -1  # no flag, no stamp, no compensation


@dataclass(frozen=True)
class DecisionParams:
    """Frozen parameters of the decision, in agent ticks."""

    count: int
    quorum: int | None  # None: a majority of the voters still in the team
    hold: int
    commit: int
    grace: int  # 0 unless ``both``
    vote_every: int
    excludes: bool

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> DecisionParams:
        acc, rate = scenario.accommodation, scenario.agents.rate
        return cls(
            count=scenario.robots.count,
            quorum=acc.quorum,
            hold=round(acc.hold * rate),
            commit=round(acc.commit_lag * rate),
            grace=round(acc.compensation.grace * rate) if acc.mode == "both" else 0,
            vote_every=acc.vote_every,
            excludes=acc.excludes,
        )

    def quorum_of(self, voters: int) -> int:
        """Votes needed among ``voters`` observers: the scenario's quorum (at most the voters), else a majority."""
        if voters <= 0:
            return 1
        return min(self.quorum, voters) if self.quorum is not None else voters // 2 + 1


@dataclass(frozen=True)
class VoteBook:
    """Every origin's newest known row; arrays are indexed by 0-based robot."""

    stamp: np.ndarray  # (N,) int: tick of the newest row of origin v, NONE if none known
    since: np.ndarray  # (N, N) int: since[v, k], the tick v's flag on k has been up from, NONE if down
    compensated: np.ndarray  # (N,) int: tick from which origin v compensates itself, NONE if not
    gave_up: np.ndarray  # (N,) int: tick from which origin v says it cannot compensate, NONE if not

    @classmethod
    def empty(cls, count: int) -> VoteBook:
        none = np.full(count, NONE)
        return cls(stamp=none, since=np.full((count, count), NONE), compensated=none, gave_up=none)


def write_own_row(
    book: VoteBook, observer: int, active: np.ndarray, tick: int, compensated: int, gave_up: int = NONE
) -> VoteBook:
    """Observer's row at ``tick`` from its alarms ``active`` (N,) bool: a flag keeps its start while it stays up."""
    since = book.since.copy()
    row = since[observer]
    since[observer] = np.where(active, np.where(row >= 0, row, tick), NONE)
    stamp = book.stamp.copy()
    stamp[observer] = tick
    comp, gave = book.compensated.copy(), book.gave_up.copy()
    comp[observer], gave[observer] = compensated, gave_up
    return VoteBook(stamp=stamp, since=since, compensated=comp, gave_up=gave)


def merge(book: VoteBook, received: VoteBook, receiver: int, ignored: np.ndarray) -> VoteBook:
    """``received`` (a neighbour's book) into ``book``: per origin the newer row; never the receiver's own
    row, nor rows of the origins in ``ignored`` (N,) bool (robots this agent has excluded)."""
    newer = received.stamp > book.stamp
    newer[receiver] = False
    newer &= ~ignored
    if not newer.any():
        return book
    return VoteBook(
        stamp=np.where(newer, received.stamp, book.stamp),
        since=np.where(newer[:, None], received.since, book.since),
        compensated=np.where(newer, received.compensated, book.compensated),
        gave_up=np.where(newer, received.gave_up, book.gave_up),
    )


def switch_ticks(book: VoteBook, params: DecisionParams, members: np.ndarray, grace: bool = True) -> np.ndarray:
    """(N,) int: for every robot k in ``members`` (N,) bool, the tick s* its quorum sets (NONE: no quorum)."""
    count = params.count
    out = np.full(count, NONE)
    done = book.since + params.hold  # (V, K): when each held flag completed its hold
    held = (book.since >= 0) & (done <= book.stamp[:, None]) & members[:, None]
    if not held.any():  # the common case: no flag has held anywhere
        return out
    for k in np.flatnonzero(members & held.any(axis=0)):
        voters = members.copy()
        voters[k] = False
        valid = held[:, k] & voters
        need = params.quorum_of(int(voters.sum()))
        if int(valid.sum()) < need:
            continue
        completed = int(np.sort(done[valid, k])[need - 1])
        if grace and params.grace:
            compensating_from, gave_up = int(book.compensated[k]), int(book.gave_up[k])
            if gave_up >= 0:  # the grace ends when the robot says it cannot compensate
                completed = min(completed + params.grace, max(completed, gave_up))
            # a second fault of a robot that compensates its first gets no second grace
            elif compensating_from < 0 or bool((book.since[valid, k] <= compensating_from).any()):
                completed += params.grace
        out[k] = completed + params.commit
    return out


def decide(
    book: VoteBook,
    params: DecisionParams,
    members: np.ndarray,
    own_active: np.ndarray,
    tick: int,
    due: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) bool: the robots this agent excludes at ``tick``: a quorum's switch tick reached and its own
    alarm on the robot up (``own_active`` (N,) bool); ``members`` (N,) bool the team as this agent sees it;
    ``due`` the book's :func:`switch_ticks` if the caller has them already."""
    if not params.excludes:
        return np.zeros(params.count, bool)
    if due is None:
        due = switch_ticks(book, params, members)
    return (due >= 0) & (tick >= due) & own_active & members


def quorum_reached(book: VoteBook, params: DecisionParams, members: np.ndarray, robot: int) -> bool:
    """Whether a quorum of the others has held a flag on ``robot`` (no commit lag, no grace): what starts
    a robot's compensation."""
    held = switch_ticks(book, params, members, grace=False)
    return bool(held[robot] >= 0)
