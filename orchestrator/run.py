"""The emulator's orchestrator (``zenfdi run``): launch, gate on liveliness, start, record, stop, score.

Embedded default: this process opens a Zenoh *router* listening on a free loopback port and spawns
the plant and one agent process per robot as clients of it. With ``launch="none"`` it launches
nothing and waits for the expected processes to appear (docker-compose, other hosts).
"""

from __future__ import annotations

import datetime as dt
import resource
import secrets
import socket
import sys
import time
from pathlib import Path
from typing import Any

import threading
from collections import deque


from zenfdi import wire
from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.control import fault_message, link_message, parse_fault, parse_link
from zenfdi.errors import WireError
from zenfdi.errors import RunError
from zenfdi.keys import Keys, check_run_id, robot_of
from zenfdi.orchestrator.children import Children
from zenfdi.orchestrator.recorder import Recorder
from zenfdi.process import StopFlag, install_stop_signals
from zenfdi.scenario import Scenario, scenario_to_yaml

CHECKPOINT_EVERY = 10.0  # s between trace checkpoints on disk
POLL_PERIOD = 0.02  # s


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def default_run_id(scenario: Scenario) -> str:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return check_run_id(f"{scenario.name[:40]}-{stamp}-{secrets.token_hex(2)}")


class Orchestrator:
    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        run_id: str | None = None,
        launch: str = "all",
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        wait: float = 30.0,
        echo: bool = True,
        figures: bool = True,
    ) -> None:
        if launch not in ("all", "none"):
            raise RunError(f"--launch: expected all or none but found {launch!r}")
        self.scenario, self.out, self.launch, self.wait, self.figures = scenario, Path(out), launch, wait, figures
        self.run_id = check_run_id(run_id) if run_id else default_run_id(scenario)
        self.keys = Keys(self.run_id)
        if not listen and not connect:
            listen = [f"tcp/127.0.0.1:{free_port()}"]
        self.listen, self.connect = listen or [], connect or []
        # with only a listen endpoint we are the router; connecting to one, we are its client
        self.mode = "client" if self.connect else "router"
        self.children = Children(echo=echo)
        self.stop = StopFlag()
        self.lost: list[dict[str, Any]] = []
        self.rejoined: list[dict[str, Any]] = []
        self.faults = list(scenario.faults)  # scheduled, then injected ones appended (ends may change)
        self.injected: set[int] = set()  # indices in self.faults that came from `zenfdi inject`
        self.timeline: list[dict[str, Any]] = []
        self.link_changes: list[dict[str, Any]] = []
        self._start_wall: float | None = None
        self._outbox: deque[tuple[str, bytes]] = deque()  # control messages to publish from the main loop
        self._inject_lock = threading.Lock()
        self.interrupted: str | None = None

    def endpoint_for_children(self) -> list[str]:
        return self.connect or [e.replace("0.0.0.0", "127.0.0.1") for e in self.listen]

    def _spawn(self) -> None:
        base = [sys.executable, "-m", "zenfdi"]
        connect = [arg for e in self.endpoint_for_children() for arg in ("--connect", e)]
        common = ["--run", self.run_id, *connect, "--wait", str(self.wait)]
        children = [self.children.spawn("plant", [*base, "plant", *common])]
        for robot in range(1, self.scenario.robots.count + 1):
            children.append(self.children.spawn(f"agent-{robot}", [*base, "agent", "--robot", str(robot), *common]))
        print("orchestrator | spawned " + " ".join(f"{c.name}={c.pid}" for c in children), flush=True)

    def _await_processes(self, bus: ZenohBus, watch) -> None:
        expected = {self.keys.alive_plant} | {self.keys.alive_agent(i) for i in range(1, self.scenario.robots.count + 1)}
        present: set[str] = set()
        deadline = time.monotonic() + self.wait
        while expected - present:
            for key, alive in watch.drain():
                (present.add if alive else present.discard)(key)
            for child in self.children.exited():
                last = child.tail[-1] if child.tail else "(no output)"
                raise RunError(f"{child.name} exited with code {child.process.returncode} before the start: {last}")
            if self.stop:
                raise RunError(f"interrupted ({self.stop.reason}) while waiting for the processes")
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(k.rsplit("@alive/", 1)[-1] for k in expected - present))
                raise RunError(f"expected every process to declare its liveliness within {self.wait:.0f} s but {missing} did not")
            watch.wait(0.1)

    def run(self) -> dict[str, Any]:
        install_stop_signals(self.stop)
        started = time.time()
        try:
            with ZenohBus.open(zenoh_config(self.mode, self.listen, self.connect), self.wait, "for the orchestrator ") as bus:
                return self._run(bus, started)
        finally:
            self.children.stop_all(grace=0.0)

    def _run(self, bus: ZenohBus, started: float) -> dict[str, Any]:
        scenario, keys = self.scenario, self.keys
        served = wire.pack_control("scenario", yaml=scenario_to_yaml(scenario))
        bus.answer(keys.scenario, lambda _request: served)
        bus.answer(keys.inject, self._inject)
        token = bus.declare_alive(keys.alive_orchestrator)
        recorder = Recorder(bus, scenario, keys, self.out)
        watch = bus.watch_alive(f"{keys.root}/@alive/**")
        plant_watch = bus.watch_alive(keys.alive_plant)
        print(f"orchestrator | run {self.run_id}: {self.mode} on {', '.join(self.listen or self.connect)}, "
              f"{scenario.robots.count} agents at {scenario.agents.rate:g} Hz, plant at {scenario.plant.rate:g} Hz", flush=True)
        if self.launch == "all":
            self._spawn()
        self._await_processes(bus, watch)
        print(f"orchestrator | every process declared its liveliness {time.time() - started:.1f} s after launch", flush=True)
        plant_watch.drain()
        start_wall = time.time() + scenario.emulator.start_delay
        self._start_wall = start_wall
        for _ in range(3):  # repeated: a start lost by one process must not stall the run
            bus.publish(keys.start, wire.pack_control("start", start_wall=start_wall, run=self.run_id))
            time.sleep(0.05)
        print(f"orchestrator | all {scenario.robots.count + 1} processes ready; t = 0 at {start_wall:.3f}", flush=True)
        end_wall = start_wall + scenario.duration
        next_checkpoint = start_wall + CHECKPOINT_EVERY
        while time.time() < end_wall + 0.2 and not self.stop:
            recorder.poll()
            while self._outbox:
                bus.publish(*self._outbox.popleft())
            for key, alive in watch.drain():
                robot = robot_of(key)
                if alive:
                    if robot is not None and "/agent/" in key and any(e["robot"] == robot for e in self.lost):
                        self.rejoined.append({"robot": robot, "t": round(time.time() - start_wall, 3)})
                        print(f"orchestrator | agent {robot} back at t = {self.rejoined[-1]['t']} s", flush=True)
                    continue
                if time.time() >= end_wall - scenario.agent_dt:
                    continue  # tokens going away at the end of the run are processes ending normally
                if robot is not None and "/agent/" in key:
                    self.lost.append({"robot": robot, "t": round(time.time() - start_wall, 3)})
                    self.timeline.append({"t": self.lost[-1]["t"], "what": "agent_lost", "robot": robot})
                    print(f"orchestrator | agent {robot} lost at t = {self.lost[-1]['t']} s", flush=True)
                    if scenario.emulator.on_agent_loss == "stop":
                        self.stop.set(f"agent {robot} lost")
                elif key == keys.alive_plant:
                    self.stop.set("plant lost")
            if time.time() > next_checkpoint:
                recorder.write_traces()
                next_checkpoint += CHECKPOINT_EVERY
            self.stop.wait(POLL_PERIOD)
        self.interrupted = self.stop.reason or None
        bus.publish(keys.stop, wire.pack_control("stop"))
        self._collect_stats(recorder)
        how = self.children.stop_all(grace=2.0)
        token.undeclare()
        extra = {
            "run_id": self.run_id,
            "interrupted": self.interrupted,
            "timeline": sorted(self.timeline, key=lambda e: e["t"]),
            "lost_agents": self.lost,
            "rejoined_agents": self.rejoined,
            "process_exit": how,
            "timing": timing_figures(scenario, recorder, time.time() - started),
        }
        summary = recorder.finish("emulator", extra=extra, figures=self.figures, faults=self.faults, injected=self.injected,
                                  link_changes=self.link_changes)
        print(f"orchestrator | results in {self.out}" + (f" (interrupted: {self.interrupted})" if self.interrupted else ""), flush=True)
        return summary

    def _inject(self, request: bytes) -> bytes:
        """Handle one ``zenfdi inject`` query (on a bus thread): validate, queue, answer in one line."""
        try:
            body = wire.unpack_control(request, "inject")
            if self._start_wall is None:
                raise WireError("the run has not started yet")
            now = round(time.time() - self._start_wall, 3)
            with self._inject_lock:
                reply = self._apply_injection(body, now)
            return wire.pack_control("injected", ok=True, message=reply)
        except WireError as exc:
            return wire.pack_control("injected", ok=False, message=str(exc))

    def _apply_injection(self, body: dict[str, Any], now: float) -> str:
        count = self.scenario.robots.count
        action = body.get("action")
        if action == "fault":
            data = dict(body.get("fault") or {})
            if data.get("start", "now") == "now":
                data["start"] = now
            fault = parse_fault(data)
            if not 1 <= fault.robot <= count:
                raise WireError(f"fault.robot: expected a robot in 1..{count} but found {fault.robot}")
            self.faults.append(fault)
            self.injected.add(len(self.faults) - 1)
            self._outbox.append((self.keys.fault_control, fault_message("add", fault)))
            self.timeline.append({"t": now, "what": "fault_injected", "index": len(self.faults) - 1, **fault.model_dump(mode="json")})
            return f"fault {len(self.faults) - 1} ({fault.kind} on robot {fault.robot}) from t = {fault.start} s"
        if action == "end_fault":
            index = body.get("index")
            if not isinstance(index, int) or not 0 <= index < len(self.faults):
                raise WireError(f"index: expected a fault index in 0..{len(self.faults) - 1} but found {index!r}")
            end = max(now, self.faults[index].start + 1e-3)
            old = self.faults[index]
            self.faults[index] = old.model_copy(update={"end": end})
            self._outbox.append((self.keys.fault_control, fault_message("end", old, end)))
            self.timeline.append({"t": now, "what": "fault_ended", "index": index, "robot": old.robot, "kind": old.kind})
            return f"fault {index} ({old.kind} on robot {old.robot}) ends at t = {end} s"
        if action == "link":
            data = dict(body.get("link") or {})
            source, target = data.pop("from", None), data.pop("to", None)
            if (source, target) not in [tuple(a) for a in self.scenario.listened_arcs()]:
                raise WireError(f"link: expected an arc of the graph (from, to) but found ({source}, {target})")
            settings = parse_link({**self.scenario.network.settings(source, target).model_dump(), **data})
            self._outbox.append((self.keys.link_control, link_message(source, target, settings)))
            change = {"t": now, "what": "link_changed", "from": source, "to": target, **settings.model_dump(mode="json")}
            self.timeline.append(change)
            self.link_changes.append(change)
            return f"link {source}->{target} changed at t = {now} s"
        raise WireError(f"action: expected fault, end_fault or link but found {action!r}")

    def _collect_stats(self, recorder: Recorder) -> None:
        """Wait (bounded) for the final statistics of every process still alive."""
        lost = {entry["robot"] for entry in self.lost} - {entry["robot"] for entry in self.rejoined}
        expected = set(range(1, self.scenario.robots.count + 1)) - lost
        deadline = time.monotonic() + 3.0 + 0.05 * self.scenario.robots.count
        while time.monotonic() < deadline:
            recorder.poll()
            if expected <= set(recorder.agent_stats) and recorder.plant_stats is not None:
                return
            time.sleep(POLL_PERIOD)


def timing_figures(scenario: Scenario, recorder: Recorder, wall: float) -> dict[str, Any]:
    agents = recorder.agent_stats
    missed = {str(r): s.get("missed_ticks") for r, s in sorted(agents.items())}
    scheduled = sum(s.get("scheduled_ticks", 0) for s in agents.values())
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    me = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "wall_s": wall,
        "missed_ticks": missed,
        "missed_tick_fraction": (sum(v or 0 for v in missed.values()) / scheduled) if scheduled else None,
        "agent_cpu_per_tick_s": {str(r): s.get("cpu_per_tick_s") for r, s in sorted(agents.items())},
        "cpu_s": {
            "children": children.ru_utime + children.ru_stime,
            "orchestrator": me.ru_utime + me.ru_stime,
        },
    }
