"""The lockstep runner (``zenfdi simulate``): the whole team in one process, deterministically, with the
agents' core stepped as one batch of every observer.

It runs what the emulator's processes run, without the bus between them: the core
(:func:`agents.core.agent_step`, the batch an agent process calls with one observer), each robot's
reception rules and link models (:class:`agents.reception.Reception`, seeded per link), the message
faults, and the plant node (its dynamics batched over the steps of an agent period). The messages
themselves are handed over undecoded; alarms, statistics and plant events still go over an in-memory
bus to the recorder, which writes the same results layout as the emulator's.

Order within an agent period, as in the reference runner (:mod:`tests.support.reference`, the
nodes of the emulator one by one, which
``tests/unit/orchestrator/lockstep/test_lockstep_equivalence.py`` compares it with):
every agent ticks on the poses stamped t_n and the Y_j its neighbours published at t_(n-1)
(synchronous update, one period of message age); then the plant integrates the period in
``plant_steps_per_tick`` steps with the commands just sent.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zenfdi.agents.accommodation.decision import VoteBook
from zenfdi.agents.accommodation.team import Accommodator, vote_links
from zenfdi.agents.core import AgentOutputs, AgentParams, AgentState, agent_step, initial_agent_state
from zenfdi.agents.node import agent_stats, link_alarm_changes
from zenfdi.agents.observer import neighbour_sum
from zenfdi.agents.publishing import Sender
from zenfdi.agents.reception import Reception
from zenfdi.agents.recovery import Recovery, recovery_for
from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.agents.thresholds.tables import thresholds_for
from zenfdi.bus.memory import MemoryBus
from zenfdi.network import LinkModel
from zenfdi.orchestrator.foxglove.outlets import LiveServer
from zenfdi.orchestrator.foxglove.view import MCAP_NAME, RunView
from zenfdi.orchestrator.results.summary import Summary
from zenfdi.orchestrator.run.preflight import preflight, warn_at_start
from zenfdi.orchestrator.run.recorder import Recorder, summarize, write_summary
from zenfdi.plant.node import PlantNode, plant_rng
from zenfdi.scenario import MESSAGE_FAULT_TYPES, MessageFault, Scenario
from zenfdi.stats import DropCounter
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

POLL_EVERY = 50  # agent ticks between recorder polls (the memory bus keeps everything until then)


@dataclass
class RunTime:
    """The run time of a lockstep run, which the memory bus stamps each receipt with (a clock)."""

    t: float = 0.0

    def __call__(self) -> float:
        return self.t


Inbox = list[tuple[msg.Estimate, float]]  # Y_j sent on a link and not yet taken by its receiver, with when


@dataclass
class Member:
    """One robot of the team as its agent process would keep it, less the core state (batched)."""

    robot: int
    reception: Reception
    inboxes: dict[int, Inbox]  # by in-neighbour
    sender: Sender
    drops: DropCounter = field(default_factory=DropCounter)  # only recovery's messages are decoded
    recovery: Recovery | None = None  # with agents.recovery.enabled: its requests and answers go over the bus

    def take(self, now: float) -> None:
        """What the agent's tick drains: every Y_j sent since, offered to its link model, then released."""
        for j, inbox in self.inboxes.items():
            for estimate, received in inbox:
                self.reception.receive_estimate(j, estimate, received)
            inbox.clear()
            released = self.reception.release(j, now)
            if self.recovery is not None:
                self.recovery.collect(j, now, 0.0, released)


class Team:
    """Every agent of the scenario, their core stepped as one batch."""

    def __init__(self, scenario: Scenario, thresholds: np.ndarray, age: AgeBound, bus: MemoryBus, keys: Keys) -> None:
        """``thresholds`` (T, N, N) m: every observer's rows."""
        self.scenario, self.bus, self.keys = scenario, bus, keys
        count = self.count = scenario.robots.count
        self.dt = scenario.agent_dt
        self.params = AgentParams.from_scenario(scenario, range(count), thresholds)
        self.members = [
            Member(
                robot=robot,
                reception=Reception(scenario, robot, age),
                inboxes={j: [] for j in scenario.in_neighbours(robot)},
                sender=Sender(robot, self._message_faults(scenario, robot), frozen_y={}),
            )
            for robot in range(1, count + 1)
        ]
        for member in self.members:  # recovery's requests on the memory bus, answered at once, at run time
            member.recovery = recovery_for(
                bus, scenario, keys, member.robot, member.reception, member.drops, "lockstep"
            )
        self.recovering = [m.recovery for m in self.members if m.recovery is not None]
        # the inbox of every link j -> i, by sender j: where what j sends goes
        self.outboxes: list[list[Inbox]] = [[] for _ in range(count)]
        for member in self.members:
            for j, inbox in member.inboxes.items():
                self.outboxes[j - 1].append(inbox)
        self.state: AgentState | None = None
        self.ticks = 0
        self.rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []  # telemetry not handed over yet
        # accommodation (issue 23): None with ``accommodation: none``, which leaves every step as it was
        self.accommodator: Accommodator | None = None
        self.vote_links: list[dict[int, LinkModel]] = []
        if scenario.accommodation.mode != "none":
            self.accommodator = Accommodator.create(scenario, range(count), thresholds, age, self.params.reference)
            self.params = dataclasses.replace(
                self.params, thresholds=self.accommodator.table, reference=self.accommodator.reference
            )
            self.vote_links = [vote_links(scenario, robot) for robot in range(1, count + 1)]
        self.link_rows: list[tuple[list[list[float]], list[list[float]]]] = []  # per tick: each member's ages, delays
        for robot in range(1, count + 1):
            for key in (keys.alarm(robot), keys.link_alarm(robot), keys.stats(robot)):
                bus.advertise(key, must_arrive=True)

    @staticmethod
    def _message_faults(scenario: Scenario, robot: int) -> list[MessageFault]:
        return [f for f in scenario.faults if isinstance(f, MESSAGE_FAULT_TYPES) and f.robot == robot]

    def start(self, poses: list[msg.Pose]) -> None:
        """Y_i(0) from the poses of t = 0, sent before the run (stamped one period before t = 0)."""
        for member, pose in zip(self.members, poses, strict=True):
            member.reception.receive_pose(pose)
            member.reception.pose = member.reception.pose_at(0.0)
        own = np.array([self._pose(m, 0.0).measured_y for m in self.members])
        self.state = initial_agent_state(self.params, own)
        for member in self.members:
            initial = msg.Estimate(Header(member.robot, 0, -self.dt, 0.0), self.state.observer.y[member.robot - 1])
            self._send(member.robot, initial, 0.0)

    @staticmethod
    def _pose(member: Member, t: float) -> msg.Pose:
        pose = member.reception.pose_at(t)
        if pose is None:
            raise RuntimeError("the plant sends every pose before the agents tick")  # internal
        return pose

    def _send(self, robot: int, estimate: msg.Estimate, now: float) -> None:
        for inbox in self.outboxes[robot - 1]:
            inbox.append((estimate, now))

    def receive_poses(self, poses: list[msg.Pose]) -> None:
        for member, pose in zip(self.members, poses, strict=True):
            member.reception.receive_pose(pose)

    def tick(self, tick: int) -> AgentOutputs:
        """Every agent's tick ``tick`` at run time t = tick dt; returns the batch's outputs."""
        if self.state is None:
            raise RuntimeError("the team ticks only once started")  # internal
        t = tick * self.dt
        count = self.count
        poses, sums, heard, ages, delays = [], [], [], [], []
        for member in self.members:
            member.take(t)
            reception = member.reception
            pose = reception.pose = self._pose(member, t)
            inputs, events = reception.inputs(t, pose)
            if events:
                for link_change in link_alarm_changes(member.robot, member.sender.seq, events, t):
                    self.bus.publish(self.keys.link_alarm(member.robot), msg.encode(link_change))
            poses.append(pose)
            ages.append(list(reception.used_ages))
            delays.append(list(reception.used_delays))
            total, used = neighbour_sum(inputs, count)
            sums.append(total)
            heard.append(used)
        # np.array of equal-shaped arrays is np.stack's result at a fifth of its cost for these small ones
        own = np.array([p.x for p in poses]) - np.array([p.applied for p in poses])  # each pose's measured_y
        measured = own
        if self.accommodator is not None:
            own = self.accommodator.own_y(own)
        self.state, out = agent_step(
            self.state, self.params, own, np.array(sums), np.array(heard, dtype=np.intp), tick, t, self.dt
        )
        if self.accommodator is not None:
            out = self._accommodate(tick, t, out, measured)
        self.ticks += 1
        for b, member in enumerate(self.members):
            header, y, alarms = member.sender.tick(out, b, t, t)
            if y is not None:
                estimate = msg.Estimate(header, y)
                if member.recovery is not None:  # as the node: requests and answers ride the Y
                    estimate = msg.Estimate(header, y, *member.recovery.carry(t))
                self._send(member.robot, estimate, t)
                if member.recovery is not None:
                    member.recovery.published(estimate)
            for change in alarms:
                self.bus.publish(self.keys.alarm(member.robot), msg.encode(change))
        for recovery in self.recovering:  # once every Y of the tick is out, as each agent after its step
            recovery.ask(t, t)
        self.rows.append((t, out.residuals, out.thresholds, out.x_hat))
        self.link_rows.append((ages, delays))
        return out

    def _accommodate(self, tick: int, t: float, out: AgentOutputs, measured: np.ndarray) -> AgentOutputs:
        """Votes in, decisions and estimators, votes out; what an exclusion changes in the links and params."""
        acc = self.accommodator
        if acc is None or self.state is None:
            raise RuntimeError("accommodation only with an accommodator, once started")  # internal
        for b, links in enumerate(self.vote_links):
            for model in links.values():
                for _when, received in model.release(t):
                    acc.receive_votes(b, received)
        before = acc.members.copy()
        commands = acc.after_step(tick, self.state.alarms.active, measured, out.command)
        for b, member in enumerate(self.members):
            for k in np.flatnonzero(before[b] & ~acc.members[b]):
                self._forget(member, int(k) + 1)
        self.params = dataclasses.replace(self.params, reference=acc.reference)
        if acc.votes_due(tick):
            for b, robot in enumerate(range(1, self.count + 1)):
                book: VoteBook = acc.outgoing(b, tick)
                for receiver in range(self.count):
                    vote_link = self.vote_links[receiver].get(robot)
                    if vote_link is not None and acc.members[receiver, b]:
                        vote_link.offer(book, t)
        return dataclasses.replace(out, command=commands)

    def _forget(self, member: Member, robot: int) -> None:
        """Member stops listening to an excluded robot: its Y link and its vote link."""
        inbox = member.inboxes.pop(robot, None)
        if inbox is not None:
            self.outboxes[robot - 1] = [box for box in self.outboxes[robot - 1] if box is not inbox]
        member.reception.forget(robot)
        self.vote_links[member.robot - 1].pop(robot, None)

    def hand_over_telemetry(self, recorder: Recorder) -> None:
        """The ticks recorded since the last call, to the recorder, as each agent's telemetry batches."""
        if not self.rows:
            return
        time = np.array([row[0] for row in self.rows])
        residual, threshold, x_hat = (np.stack([row[k] for row in self.rows], axis=1) for k in (1, 2, 3))
        links, rows = self.link_rows, len(self.rows)
        self.rows, self.link_rows = [], []
        for b, member in enumerate(self.members):
            header = Header(member.robot, member.sender.seq, float(time[-1]), float(time[-1]))
            degree = len(member.reception.columns)  # an excluded neighbour keeps its column
            age = np.array([tick[0][b] for tick in links], dtype=np.float64).reshape(rows, degree)
            delay = np.array([tick[1][b] for tick in links], dtype=np.float64).reshape(rows, degree)
            batch = msg.AgentTelemetry(header, time, residual[b], threshold[b], x_hat[b], 0, age, delay)
            recorder.record_agent_telemetry(batch)

    def finish(self, end: float) -> None:
        """What each agent's last tick would still have taken (Y_j sent at that tick by a robot that
        ticks before it), then every agent's final statistics."""
        last = (self.scenario.ticks - 1) * self.dt
        for member in self.members:
            for j, inbox in member.inboxes.items():
                if j < member.robot:
                    for estimate, received in inbox:
                        member.reception.receive_estimate(j, estimate, received)
                    member.reception.release(j, last)
        for member in self.members:
            recovery = member.recovery.stats() if member.recovery is not None else None
            acc = self.accommodator.reported(member.robot) if self.accommodator is not None else None
            published, reception = member.sender.published, member.reception
            stats = agent_stats(member.robot, self.ticks, 0, published, member.drops, reception, None, recovery, acc)
            final = msg.AgentFinal(Header(member.robot, member.sender.seq, 0.0, end), stats)
            self.bus.publish(self.keys.stats(member.robot), msg.encode(final))


class Track:
    """The true positions at every tick, kept only when the scenario names ``accommodation``: what its
    accommodation is scored on, with the events the agents report (:func:`analysis.accommodation.score_run`,
    the emulator's scorer too)."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.points: list[np.ndarray] = []

    def add(self, t: float, points: np.ndarray) -> None:
        self.t.append(t)
        self.points.append(points.copy())

    def write(self, out: Path, scenario: Scenario, recorder: Recorder) -> None:
        from zenfdi.orchestrator.analysis.accommodation import score_run

        t, points = np.array(self.t), np.array(self.points)
        score_run(out, scenario, dict(sorted(recorder.agent_stats.items())), recorder.alarm_events, t, points)


def simulate(
    scenario: Scenario,
    out: Path,
    figures: bool = True,
    progress: Callable[[float], None] | None = None,
    on_tick: Callable[[int, AgentOutputs], None] | None = None,
    age: AgeBound | None = None,
    mcap: bool | None = None,
    live: LiveServer | None = None,
    pace: float = 1.0,
) -> Summary:
    """Run the scenario to its end and write the results layout in ``out``; returns the summary.

    ``progress`` gets the fraction done now and then; ``on_tick`` every observer's outputs (one batch,
    the observer of robot b + 1 at row b) at every tick; ``age``: the bound :func:`preflight` gave, if
    the caller has checked already. ``mcap``: write ``run.mcap`` (default: the scenario's
    ``outputs.mcap``); ``live``: also show the run on this live server, played at ``pace`` times real
    time (0: as fast as it goes).
    """
    now = RunTime()
    bus = MemoryBus(clock=now)
    keys = Keys("lockstep")
    if age is None:
        age = preflight(scenario, "lockstep", out)
    warn_at_start(scenario, age)
    table = thresholds_for(scenario, range(scenario.robots.count), age)
    mcap = scenario.outputs.mcap if mcap is None else mcap
    view = RunView(scenario, "lockstep", Path(out) / MCAP_NAME if mcap else None, live, age)
    recorder = Recorder(bus, scenario, keys, out, view=view if view.enabled else None)
    wall0 = time.time()
    view.start(wall0)
    poll_every = 1 if live is not None else POLL_EVERY  # a live viewer sees every tick as it happens
    team = Team(scenario, table.values, age, bus, keys)
    plant = PlantNode(bus, scenario, keys, plant_rng(scenario))
    plant.telemetry_sink = recorder.record_plant_telemetry
    agent_dt, plant_dt, ratio = scenario.agent_dt, scenario.plant_dt, scenario.plant_steps_per_tick
    team.start(plant.measure_poses(0.0, 0.0))
    track = Track() if "accommodation" in scenario.model_fields_set else None
    for n in range(scenario.ticks):
        now.t = n * agent_dt
        if track is not None:
            track.add(n * agent_dt, plant.state.points)
        outputs = team.tick(n)
        if on_tick is not None:
            on_tick(n, outputs)
        first = n * ratio
        now.t = t = first * plant_dt
        for member, command in zip(team.members, outputs.command, strict=True):
            plant.accept_command(member.robot, member.sender.seq, command, t, t)
        plant.advance(first, ratio, t)
        last = first + ratio - 1
        now.t = last * plant_dt
        team.receive_poses(plant.measure_poses(last * plant_dt + plant_dt, now.t))
        plant.flush_telemetry_if_due(now.t)
        if n % poll_every == 0:
            team.hand_over_telemetry(recorder)
            recorder.poll()
            if progress is not None:
                progress(n / scenario.ticks)
        if live is not None and pace > 0:
            time.sleep(max(0.0, wall0 + (n + 1) * agent_dt / pace - time.time()))
    end = scenario.ticks * agent_dt
    team.hand_over_telemetry(recorder)
    team.finish(end)
    plant.finish(end)
    summary = write_results(scenario, recorder, out, age, figures)
    if track is not None:
        track.write(Path(out), scenario, recorder)
    return summary


def write_results(scenario: Scenario, recorder: Recorder, out: Path, age: AgeBound, figures: bool) -> Summary:
    """The end of a lockstep run, whichever runner drove it: traces, summary, figures."""
    recorder.close()
    summary = summarize(scenario, recorder, "lockstep", age=age)
    summary = write_summary(Path(out), summary)
    if recorder.view is not None:
        recorder.view.finish(summary)
    if figures:
        from zenfdi.orchestrator.analysis.figures import render_figures

        render_figures(Path(out))
    return summary
