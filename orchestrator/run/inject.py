"""The orchestrator's side of ``zenfdi inject``: validate a request, queue the change for the plant
and agents, record it in the run's timeline. Requests arrive on a bus thread; the main loop
publishes what :meth:`InjectionDesk.take_outbox` returns."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from zenfdi.errors import WireError
from zenfdi.injection import parse_link
from zenfdi.orchestrator.analysis.scoring import LinkChangeAt
from zenfdi.scenario import Fault, Scenario
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys
from zenfdi.wire.messages import runtime_fault


class InjectionDesk:
    """The orchestrator's end of ``zenfdi inject``: validates each request, forwards it on the
    control keys and keeps the run's timeline of faults."""

    def __init__(self, scenario: Scenario, keys: Keys, clock: Callable[[], float | None]) -> None:
        """``clock()`` is the run time now, or None before the start."""
        self.scenario, self.keys, self.clock = scenario, keys, clock
        self.faults: list[Fault] = list(scenario.faults)  # scheduled, then injected ones appended
        self.injected: set[int] = set()  # indices in faults that came from `zenfdi inject`
        self.timeline: list[dict[str, Any]] = []
        self.link_changes: list[LinkChangeAt] = []
        self._outbox: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self._expect = msg.Expect.process(scenario.robots.count)

    def handle(self, request: bytes) -> bytes:
        """One query on ``@ctl/inject``: the encoded answer (done, or refused with the reason)."""
        try:
            body = msg.decode(msg.InjectRequest, request, self._expect)
            now = self.clock()
            if now is None:
                raise WireError("the run has not started yet")
            with self._lock:
                reply = self._apply(body, round(now, 3))
            return msg.encode(msg.InjectAnswer(ok=True, message=reply))
        except WireError as exc:
            return msg.encode(msg.InjectAnswer(ok=False, message=str(exc)))

    def take_outbox(self) -> list[tuple[str, bytes]]:
        with self._lock:
            out, self._outbox = self._outbox, []
        return out

    def _apply(self, request: msg.InjectRequest, now: float) -> str:
        if request.action == "fault":
            return self._add_fault(dict(request.entry or {}), now)
        if request.action == "end_fault":
            return self._end_fault(request.index if request.index is not None else -1, now)
        return self._change_link(dict(request.entry or {}), now)

    def _add_fault(self, data: dict[str, Any], now: float) -> str:
        """A fault from its start, or from now when its start is past (the plant and the agents cannot
        act in the past: it is scored from when it acted); one that would be over by now is refused."""
        if data.get("start", "now") == "now":
            data["start"] = now
        fault = runtime_fault(data, self.scenario.robots.count)
        note = ""
        if fault.end is not None and fault.end <= now:
            raise WireError(f"fault.end: expected a time after now (t = {now} s) but found {fault.end}")
        if fault.start < now:
            note = f" (its start {fault.start} s was past: applied from now)"
            fault = fault.model_copy(update={"start": now})
        self.faults.append(fault)
        index = len(self.faults) - 1
        self.injected.add(index)
        self._outbox.append((self.keys.fault_control, msg.encode(msg.FaultChange(action="add", fault=fault))))
        self.timeline.append({"t": now, "what": "fault_injected", "index": index, **fault.model_dump(mode="json")})
        return f"fault {index} ({fault.kind} on robot {fault.robot}) from t = {fault.start} s{note}"

    def _end_fault(self, index: int, now: float) -> str:
        """End a fault that acts now; one that has ended already, or not begun, is refused."""
        if not 0 <= index < len(self.faults):
            raise WireError(f"index: expected a fault index in 0..{len(self.faults) - 1} but found {index}")
        old = self.faults[index]
        if old.end is not None and old.end <= now:
            raise WireError(f"index: fault {index} ended already at t = {old.end} s")
        if old.start > now:
            raise WireError(f"index: fault {index} has not begun (it starts at t = {old.start} s); nothing to end")
        end = max(now, old.start + 1e-3)
        self.faults[index] = old.model_copy(update={"end": end})
        self._outbox.append((self.keys.fault_control, msg.encode(msg.FaultChange(action="end", fault=old, end=end))))
        self.timeline.append({"t": now, "what": "fault_ended", "index": index, "robot": old.robot, "kind": old.kind})
        return f"fault {index} ({old.kind} on robot {old.robot}) ends at t = {end} s"

    def _change_link(self, data: dict[str, Any], now: float) -> str:
        source, target = data.pop("from", None), data.pop("to", None)
        arcs = self.scenario.listened_arcs()
        if type(source) is not int or type(target) is not int or (source, target) not in arcs:
            raise WireError(f"link: expected an arc of the graph (from, to) but found ({source!r}, {target!r})")
        settings = parse_link({**self.scenario.network.settings(source, target).model_dump(), **data})
        change = msg.LinkChange(source=source, target=target, settings=settings)
        self._outbox.append((self.keys.link_control, msg.encode(change)))
        self.timeline.append(
            {"t": now, "what": "link_changed", "from": source, "to": target, **settings.model_dump(mode="json")}
        )
        self.link_changes.append(LinkChangeAt(now, source, target, settings))
        return f"link {source}->{target} changed at t = {now} s"
