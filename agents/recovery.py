"""Recovery of a lost Y (docs/recovery.md): robot i keeps its last published Y and sends them again to
an out-neighbour that asks; as a receiver it asks an in-neighbour j again for a Y_j that its playout
buffer will still need and does not hold. One class, used by the agent node (Zenoh or memory bus) and
the lockstep runner (the in-memory bus) alike.

- **Serving.** Robot j handles the requests of each out-neighbour i on ``robot/<j>/ask/<i>`` as they
  arrive (:meth:`zenfdi.bus.Bus.handle`): a :class:`~zenfdi.messages.RecoveryRequest` whose sender
  must be i (the key's asker, which the access control lets no other robot publish on), answered by
  sending again, on ``robot/<j>/resend/<i>``, each asked Y it still holds (:class:`YHistory`, the last
  ``history`` Y as it published them: a Y its message faults silenced was never sent, so it is never
  sent again). A request that does not decode is dropped and counted (``refused``).
- **Asking.** After each tick, :meth:`Reception.wanted` lists the Y_j the buffer will play out within
  the remaining slack and does not hold. Of those, a Y_j is asked for once it is overdue (``wait`` s
  after its publication) and only while a reply can still be used by its last usable tick (it comes
  at the least a round trip of the link's configured delay later); at most ``max_requests`` requests
  a tick, one per sender, each naming up to ``max_ticks`` sequence numbers, soonest needed first; the
  same Y_j is asked again only after twice ``wait``.
- **The emulated link.** A Y sent again went through the real transport both ways; at its receipt
  (run time r) the emulated link j -> i is applied to both legs, each with its own random stream: the
  request leg may lose it or delay it by d1, the reply leg may lose it or delay it by d2, so it counts
  as received at r + d1 + d2 (lockstep: r is the tick of the request). The legs take the settings and
  cut windows of j -> i, and follow its runtime changes.
- **Accepting.** A recovered Y_j goes to :meth:`Reception.receive_recovered`, which holds it only if
  it is newer than the Y_j in use and not held already; it is counted ``in_time`` if it arrived by its
  last usable tick, ``too_late`` otherwise, ``redundant`` when the original was held by then.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from zenfdi.agents.reception import Reception, Wanted
from zenfdi.agents.thresholds.age import TICK, TRANSPORT_ALLOWANCE, Runner, jitter_bound
from zenfdi.bus import Bus, Subscription
from zenfdi.errors import WireError
from zenfdi.network import LinkModel, cut_windows
from zenfdi.plausibility import EMBEDDED, embedded_problem
from zenfdi.scenario import LinkSettings, Scenario
from zenfdi.scenario.recovery import Recovery as RecoverySettings
from zenfdi.scenario.recovery import two_way
from zenfdi.seeding import Stream, generator
from zenfdi.stats import DropCounter, RecoveryStats
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys
from zenfdi.wire.messages import MAX_RECOVERY_TICKS

REQUEST, REPLY = 0, 1  # the legs of a retransmission, each with its own random stream
UNBOUNDED_JITTER = 3.0  # scales of an unbounded jitter counted as its bound when waiting for a Y


class YHistory:
    """The last ``capacity`` Y a robot published, by sequence number. Written by the agent's loop, read
    by the bus thread that handles requests: each dictionary operation is atomic under the GIL, and a
    Y being forgotten meanwhile is simply not found."""

    def __init__(self, capacity: int) -> None:
        self._order: deque[int] = deque()
        self._by_seq: dict[int, msg.Estimate] = {}
        self._capacity = capacity

    def add(self, estimate: msg.Estimate) -> None:
        seq = estimate.header.seq
        self._by_seq[seq] = estimate
        self._order.append(seq)
        if len(self._order) > self._capacity:
            self._by_seq.pop(self._order.popleft(), None)

    def __len__(self) -> int:
        return len(self._order)

    def lookup(self, seqs: tuple[int, ...]) -> tuple[msg.Estimate, ...]:
        """Those of ``seqs`` still held, in the order asked (each at most once)."""
        get = self._by_seq.get
        found = (get(s) for s in dict.fromkeys(seqs))
        return tuple(e for e in found if e is not None)


def wait_for(settings: LinkSettings, dt: float, allowance: float) -> float:
    """s after its publication by which a Y of the link should have arrived: the configured delay, the
    jitter bound (an unbounded one: three scales), the reordering delay when it reorders, one agent
    period, and the transport allowance of the runner."""
    jitter = jitter_bound(settings)
    if jitter is None:
        jitter = UNBOUNDED_JITTER * settings.jitter.scale
    reorder = settings.reorder_delay if settings.reorder else 0.0
    return settings.delay + jitter + reorder + dt + allowance


def plan_requests(
    wanted: list[Wanted],
    t: float,
    waits: dict[int, float],
    round_trips: dict[int, float],
    asked: dict[tuple[int, int], float],
    max_requests: int,
    max_ticks: int,
    dt: float,
    window: int = 0,
    cover: dict[int, tuple[int, frozenset[int]]] | None = None,
    retry: dict[int, float] | None = None,
) -> list[tuple[int, tuple[int, ...]]]:
    """The requests to send after the tick at run time t: (sender, sequence numbers), at most
    ``max_requests``, one per sender, each of at most ``max_ticks``, soonest last usable tick first.
    A wanted Y_j (sequence number s, published at ``(s - 1) dt``) is asked for when it is ``waits[j]``
    s overdue, it is needed (below), a reply can still be used by its last usable tick (it arrives
    ``round_trips[j]`` s later at the least, and is used from the first tick at or after its arrival,
    the next tick at the earliest), and it was not asked for within the last ``retry[j]`` s (default
    ``2 waits[j]``; ``asked``: (sender, seq) -> run time of the last request).

    Needed: with a lag window of K periods, the tick that plays Y_j^s out (s + D) keeps the guarantee
    without it if the buffer holds, or is using, one of Y_j^(s-K) .. Y_j^(s-1) (``cover``: sender ->
    (sequence number in use, sequence numbers held)); then Y_j^s is not asked for. With K = 0 every
    missing Y is needed."""
    chosen: dict[int, list[int]] = {}
    for want in sorted(wanted, key=lambda w: (w.last, w.sender, w.seq)):
        j = want.sender
        wait = waits[j]
        if (want.seq - 1) * dt + wait > t + TICK:
            continue
        if window and cover is not None:
            used, held = cover[j]
            lowest = want.seq - window
            if used >= lowest or any(h in held for h in range(lowest, want.seq)):
                continue
        first_use = math.ceil((t + max(round_trips[j], dt)) / dt - TICK) * dt
        if first_use > want.last + TICK:
            continue
        last_asked = asked.get((j, want.seq))
        if last_asked is not None:
            again = retry[j] if retry is not None else 2.0 * wait
            if t - last_asked < again - TICK:
                continue
        seqs = chosen.get(j)
        if seqs is None:
            if len(chosen) >= max_requests:
                continue
            seqs = chosen[j] = []
        if len(seqs) < max_ticks:
            seqs.append(want.seq)
    return [(j, tuple(seqs)) for j, seqs in chosen.items()]


@dataclass
class RecoveryLink:
    """Robot i's recovery on a one-way link j -> i (i does not send j its Y): its keys, what comes
    back, and the emulated legs."""

    ask_key: str
    answers: Subscription
    request_leg: LinkModel
    reply_leg: LinkModel


Plan = list[tuple[int, tuple[int, ...]]]  # (sender, sequence numbers) to ask for


class Recovery:
    """Robot ``robot``'s recovery, serving and asking on ``bus`` or inside its Y (docs/recovery.md)."""

    def __init__(
        self,
        bus: Bus,
        scenario: Scenario,
        keys: Keys,
        robot: int,
        reception: Reception,
        drops: DropCounter,
        runner: Runner,
    ) -> None:
        settings: RecoverySettings = scenario.agents.recovery
        self.bus, self.settings, self.robot, self.reception, self.drops = bus, settings, robot, reception, drops
        self.count, self.dt = scenario.robots.count, scenario.agent_dt
        self.allowance = TRANSPORT_ALLOWANCE if runner == "emulator" else 0.0
        self.history = YHistory(settings.history)
        self.counters: dict[str, int] = dict.fromkeys(RecoveryStats.model_fields, 0)  # RecoveryStats' fields
        self._serve_lock = threading.Lock()  # requests may be handled on several bus threads
        self.asked: dict[tuple[int, int], float] = {}
        self._expect_y = {j: msg.Expect.robot(self.count, j) for j in reception.neighbours}
        self._seq = 0
        network = scenario.network
        arcs = set(scenario.listened_arcs())
        # in-neighbours j that also listen to robot i: requests and answers ride the Y both ways
        self.carried = frozenset(j for j in reception.neighbours if two_way(arcs, j, robot))
        self.owed: dict[int, dict[int, None]] = {}  # asker -> seqs of its requests, answered in the next Y_i
        self.last_usable: dict[int, dict[int, float]] = {j: {} for j in reception.neighbours}  # seq -> run time
        self._planned: tuple[float, Plan, dict[tuple[int, int], float]] | None = None  # this tick's plan
        self._scan = dict.fromkeys(reception.neighbours, 1)  # per j: the oldest Y_j not yet found overdue
        self._again: dict[tuple[int, int], float] = {}  # (j, seq) asked for -> run time it may be asked again
        self._deferred = False  # the last plan used up a budget
        self._again_first = math.inf  # the earliest of those run times
        self.links: dict[int, RecoveryLink] = {}
        for j in reception.neighbours:
            if j in self.carried:
                continue
            link_settings, cuts = network.settings(j, robot), cut_windows(network, j, robot)
            ask_key = keys.recovery_request(j, robot)
            bus.advertise(ask_key)
            self.links[j] = RecoveryLink(
                ask_key=ask_key,
                answers=bus.subscribe(keys.recovered(j, robot), depth=4 * MAX_RECOVERY_TICKS, stamped=True),
                request_leg=LinkModel(
                    j, robot, link_settings, cuts, generator(scenario.seed, Stream.RECOVERY, j, robot, REQUEST)
                ),
                reply_leg=LinkModel(
                    j, robot, link_settings, cuts, generator(scenario.seed, Stream.RECOVERY, j, robot, REPLY)
                ),
            )
        self._settings = {j: network.settings(j, robot) for j in reception.neighbours}  # of j -> i, as it stands
        self._back = {j: network.settings(robot, j).delay for j in self.carried}  # s: the delay of i -> j
        self.waits: dict[int, float] = {}  # s after publication before a Y_j not held is asked for
        self.trips: dict[int, float] = {}  # s: the shortest round trip a request to j allows
        self.retry: dict[int, float] = {}  # s after a request to j before the same Y_j is asked for again
        for j in reception.neighbours:
            self._timing(j)
        for i in sorted({i for j, i in arcs if j == robot and not two_way(arcs, robot, i)}):  # one-way out-arcs
            resend = keys.recovered(robot, i)
            bus.advertise(resend)  # before the run: the handler publishes from a bus thread
            bus.handle(keys.recovery_request(robot, i), self._server(i, resend))

    # --- as a sender ----------------------------------------------------------------------------

    def published(self, estimate: msg.Estimate) -> None:
        """Y_i as it went out on ``robot/<i>/y``: kept (without what it carried) to be sent again."""
        self.history.add(estimate.plain())

    def _server(self, asker: int, resend: str) -> Callable[[str, bytes], None]:
        expect = msg.Expect.robot(self.count, asker)  # only the asker may publish on its request key

        def serve(_key: str, payload: bytes) -> None:
            self.serve(payload, expect, resend)

        return serve

    def serve(self, payload: bytes, expect: msg.Expect, resend: str) -> None:
        """Send again what one request asks for and the history holds (called on a bus thread)."""
        try:
            request = msg.decode(msg.RecoveryRequest, payload, expect)
        except WireError as exc:
            with self._serve_lock:
                self.counters["refused"] += 1
                self.drops.drop("recover", f"request: {exc}")
            return
        for estimate in self.history.lookup(request.seqs):
            again = msg.encode(estimate)
            self.bus.publish(resend, again)
            with self._serve_lock:
                self.counters["served"] += 1
                self.counters["served_bytes"] += len(again)

    def carry(self, t: float) -> tuple[tuple[tuple[int, tuple[int, ...]], ...], tuple[tuple[int, msg.Estimate], ...]]:
        """What the Y_i of the tick at run time t carries (called only when that Y goes out, after the
        tick's inputs): the requests to the in-neighbours that listen to i, and the answers owed to the
        out-neighbours whose requests came inside their Y since the last Y_i."""
        resends: list[tuple[int, msg.Estimate]] = []
        if self.owed:
            counters = self.counters
            for asker, owed in self.owed.items():
                for estimate in self.history.lookup(tuple(owed)):
                    resends.append((asker, estimate))
                    counters["served"] += 1
                    counters["served_bytes"] += msg.carried_bytes((asker, estimate))
            self.owed = {}
        asks: list[tuple[int, tuple[int, ...]]] = []
        if self.carried:
            plan, lasts = self._plan_for(t)
            asks = [(j, seqs) for j, seqs in plan if j in self.carried]
            for j, seqs in asks:
                self._record(j, seqs, t, lasts)
                self.counters["request_bytes"] += msg.carried_bytes((j, seqs))
        return tuple(asks), tuple(resends)

    # --- as a receiver ----------------------------------------------------------------------------

    def _plan_for(self, t: float) -> tuple[Plan, dict[tuple[int, int], float]]:
        """The requests to send after the tick of run time t, all links (made once a tick)."""
        planned = self._planned
        if planned is not None and planned[0] == t:
            return planned[1], planned[2]
        plan: Plan = []
        lasts: dict[tuple[int, int], float] = {}
        if self.due(t):
            wanted = self.reception.wanted(t)
            if wanted:
                window = self.reception.window
                cover = None
                if window:
                    links = self.reception.links
                    cover = {
                        j: (links[j].used_seq(), frozenset(e.header.seq for e in links[j].held)) for j in self.waits
                    }
                settings = self.settings
                plan = plan_requests(
                    wanted,
                    t,
                    self.waits,
                    self.trips,
                    self.asked,
                    settings.max_requests,
                    settings.max_ticks,
                    self.dt,
                    window,
                    cover,
                    self.retry,
                )
                lasts = {(w.sender, w.seq): w.last for w in wanted}
                self._forget(wanted)
                # a budget used up may have left a Y for the next tick: plan again then
                self._deferred = len(plan) >= settings.max_requests or any(
                    len(seqs) >= settings.max_ticks for _, seqs in plan
                )
        self._planned = (t, plan, lasts)
        return plan, lasts

    def _record(self, j: int, seqs: tuple[int, ...], t: float, lasts: dict[tuple[int, int], float]) -> None:
        last_usable, again = self.last_usable[j], t + self.retry[j]
        for seq in seqs:
            self.asked[(j, seq)] = t
            self._again[(j, seq)] = again
            last_usable[seq] = lasts[(j, seq)]
        self._again_first = min(self._again_first, again)
        counters = self.counters
        counters["requests"] += 1
        counters["asked"] += len(seqs)

    def ask(self, t: float, wall: float) -> None:
        """After the tick of run time t (its inputs taken, so the Y in use are that tick's): ask again,
        on the keys of the one-way links, for what the playout buffer still needs. The requests to the
        in-neighbours that listen to i went inside Y_i (:meth:`carry`); without a Y_i this tick they
        wait for the next one."""
        if not self.links:
            return
        plan, lasts = self._plan_for(t)
        for j, seqs in plan:
            link = self.links.get(j)
            if link is None:
                continue
            self._seq += 1
            payload = msg.encode(msg.RecoveryRequest(Header(self.robot, self._seq, t, wall), seqs))
            self._record(j, seqs, t, lasts)
            self.counters["request_bytes"] += len(payload)
            self.bus.publish(link.ask_key, payload)

    def due(self, t: float) -> bool:
        """Whether the request rule may ask for something at run time t, checked in a few operations a
        link before the hook lists what is wanted: some Y_j became overdue since the last tick and is
        missing, or a Y_j asked for is missing still and may be asked for again now, or the last plan
        used up a budget. Any other wanted Y_j was already left out for good (not needed, too late to be
        of use: neither changes back) or was asked for too recently."""
        found, self._deferred = self._deferred, False
        dt, links = self.dt, self.reception.links
        latest_seq = round(t / dt)  # Y_j^n, of j's tick n - 1, is the newest j can have published by now
        scan = self._scan
        for j, wait in self.waits.items():
            # Y_j^newest, published at (newest - 1) dt, is the newest overdue
            newest = min(math.floor((t - wait) / dt + TICK) + 1, latest_seq)
            first = scan[j]
            if newest < first:
                continue
            scan[j] = newest + 1
            if found:
                continue
            link = links[j]
            held = link.held
            for seq in range(max(first, link.used_seq() + 1), newest + 1):
                for estimate in held:  # a few, in increasing order
                    if estimate.header.seq >= seq:
                        break
                else:
                    found = True
                    break
                if estimate.header.seq != seq:
                    found = True
                    break
        if self._again and self._again_first <= t + TICK:
            latest, first_again = t + TICK, math.inf
            for key, again in list(self._again.items()):
                j, seq = key
                pending = links.get(j)
                if pending is None or seq <= pending.used_seq():
                    del self._again[key]
                elif again <= latest:
                    del self._again[key]  # the plan asks again if it still may
                    found = found or all(e.header.seq != seq for e in pending.held)
                else:
                    first_again = min(first_again, again)
            self._again_first = first_again
        return found

    def _forget(self, wanted: list[Wanted]) -> None:
        """Drop what was asked and is no longer wanted (played out, held, or past its last tick)."""
        if len(self.asked) <= 4 * len(wanted) + 64:
            return
        still = {(w.sender, w.seq) for w in wanted}
        self.asked = {key: when for key, when in self.asked.items() if key in still}
        for j, last_usable in self.last_usable.items():
            if len(last_usable) > 4 * MAX_RECOVERY_TICKS:
                self.last_usable[j] = {s: v for s, v in last_usable.items() if (j, s) in still}

    def collect(
        self, j: int, now: float, start_wall: float, released: Sequence[tuple[float, msg.Estimate]] = ()
    ) -> None:
        """Before the tick at run time ``now``, once the link model j -> i released ``released``: the
        requests and answers those Y_j carried, and on a one-way link the Y_j sent again and received
        since, through the emulated legs, and whatever they release by ``now``."""
        for when, carrier in released:
            if carrier.asks or carrier.resends:
                self._carried(j, carrier, when)
        link = self.links.get(j)
        if link is None:
            return
        counters = self.counters
        for _key, payload, received in link.answers.drain():
            counters["replies"] += 1
            counters["reply_bytes"] += len(payload)
            try:
                estimate = msg.decode(msg.Estimate, payload, self._expect_y[j])
            except WireError as exc:
                self.drops.drop("recover", f"y: {exc}")
                continue
            link.request_leg.offer(estimate.plain(), received - start_wall)
            for when, passed in link.request_leg.release(math.inf):  # the request leg's verdict, at once
                link.reply_leg.offer(passed, when)
        for when, estimate in link.reply_leg.release(now):
            self._accept(j, estimate, when)

    def _carried(self, j: int, carrier: msg.Estimate, when: float) -> None:
        """A Y_j released at run time ``when`` that carries requests or answers: j's requests to i are
        owed in the next Y_i (if j listens to i), j's answers to i are checked and held."""
        me, counters = self.robot, self.counters
        for target, seqs in carrier.asks:
            if target != me:
                continue
            if j not in self.carried:
                counters["refused"] += 1
                self.drops.drop("recover", f"request: expected none from robot {j}, which does not listen to {me}")
                continue
            owed = self.owed.setdefault(j, {})
            owed.update(dict.fromkeys(seqs))
            while len(owed) > self.settings.history:  # a long silence of Y_i: keep the newest asked
                del owed[next(iter(owed))]
        for asker, estimate in carrier.resends:
            if asker != me:
                continue
            counters["replies"] += 1
            counters["reply_bytes"] += msg.carried_bytes((asker, estimate))
            problem = embedded_problem(carrier.header, estimate.header, self.dt, self.settings.history)
            if problem is not None:
                counters["implausible"] += 1
                self.drops.drop("recover", f"resend: {problem}", EMBEDDED)
                continue
            self._accept(j, estimate, when)

    def _accept(self, j: int, estimate: msg.Estimate, when: float) -> None:
        seq = estimate.header.seq
        held = self.reception.links[j]
        last = self.last_usable[j].pop(seq, None)
        if any(e.header.seq == seq for e in held.held):
            self.counters["redundant"] += 1
            return
        if last is None:  # not awaited: answered already (asked twice), or never asked
            self.counters["redundant"] += 1
            self.reception.receive_recovered(j, estimate, when)  # held if still of use, else counted stale
            return
        kept = self.reception.receive_recovered(j, estimate, when)
        if kept and last is not None and when <= last + TICK:
            self.counters["in_time"] += 1
        else:
            self.counters["too_late"] += 1

    def change(self, source: int, settings: LinkSettings) -> None:
        """A runtime change of the link ``source`` -> i: the retransmissions' legs follow it."""
        if source not in self._settings:
            return
        self._settings[source] = settings
        link = self.links.get(source)
        if link is not None:
            link.request_leg.change(settings)
            link.reply_leg.change(settings)
        self._timing(source)

    def _timing(self, j: int) -> None:
        """When a Y_j counts as missing, the shortest round trip of a request, and when it is made again.

        On a one-way link: the derived wait (:func:`wait_for`), both legs at the link's delay, again
        after twice the wait. Inside the Y, the request reaches j after the delay of i -> j (and the
        transport allowance), j answers in its Y of its next tick from then, which i uses at its first
        tick after the delay of j -> i (the round trip, in whole periods): up to a period more than a
        direct answer. In exchange a derived wait counts no
        period of its own (the Y_j is missing at the first tick of i after it should have arrived), and
        a request is made again once its answer should have been there (the round trip, at least twice
        the wait)."""
        settings = self._settings[j]
        wait = self.settings.wait
        derived = wait_for(settings, self.dt, self.allowance)
        if j in self.carried:
            self.waits[j] = wait if wait is not None else derived - self.dt
            there = max(1, math.ceil((self._back[j] + self.allowance) / self.dt - TICK))  # j's tick that answers
            back = max(1, math.ceil((settings.delay + self.allowance) / self.dt - TICK))  # i's tick that uses it
            self.trips[j] = (there + back) * self.dt
            self.retry[j] = max(2.0 * self.waits[j], self.trips[j])
        else:
            self.waits[j] = wait if wait is not None else derived
            self.trips[j] = 2.0 * settings.delay
            self.retry[j] = 2.0 * self.waits[j]

    def stats(self) -> RecoveryStats:
        counters = self.counters
        counters["lost_request"] = sum(lost(link.request_leg) for link in self.links.values())
        counters["lost_reply"] = sum(lost(link.reply_leg) for link in self.links.values())
        return RecoveryStats(**counters)


def lost(leg: LinkModel) -> int:
    """What a leg of the emulated link dropped: cut windows and loss."""
    return leg.counters.dropped_cut + leg.counters.dropped_loss


def recovery_for(
    bus: Bus, scenario: Scenario, keys: Keys, robot: int, reception: Reception, drops: DropCounter, runner: Runner
) -> Recovery | None:
    """Robot ``robot``'s recovery when the scenario enables it, else None."""
    if not scenario.agents.recovery.enabled:
        return None
    return Recovery(bus, scenario, keys, robot, reception, drops, runner)
