"""The plant and the agents as threads on one in-memory bus: the orchestrator's logic without processes."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from zenfdi.agents.process import run_agent
from zenfdi.bus import Bus
from zenfdi.bus.memory import MemoryBus
from zenfdi.plant.process import run_plant
from zenfdi.processes.children import Exited
from zenfdi.shell import StopFlag
from zenfdi.wire.keys import Keys


@dataclass
class Role:
    name: str
    stop: StopFlag
    thread: threading.Thread
    error: BaseException | None = None
    result: object = None
    done: threading.Event = field(default_factory=threading.Event)


class ThreadLauncher:
    """A :class:`zenfdi.processes.children.Launcher` whose processes are threads on ``bus``.

    ``skip`` names roles not to start (a process that never shows up); ``kill(name)`` ends one as if
    it died (its liveliness token goes away); ``bus_for(name)``, if given, is the bus role ``name``
    uses (a view of ``bus``).
    """

    def __init__(
        self,
        bus: MemoryBus,
        wait: float = 10.0,
        skip: tuple[str, ...] = (),
        bus_for: Callable[[str], Bus] | None = None,
    ) -> None:
        self.bus, self.wait, self.skip = bus, wait, skip
        self.bus_for = bus_for or (lambda _name: bus)
        self.roles: dict[str, Role] = {}

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        keys = Keys(run_id)
        bus_for = self.bus_for
        bodies: dict[str, Callable[[StopFlag], object]] = {
            "plant": lambda stop: run_plant(bus_for("plant"), keys, stop, self.wait)
        }
        for robot in range(1, robots + 1):
            name = f"agent-{robot}"
            bodies[name] = lambda stop, robot=robot, name=name: run_agent(bus_for(name), robot, keys, stop, self.wait)
        for name, body in bodies.items():
            if name in self.skip:
                continue
            stop = StopFlag()
            role = Role(name, stop, threading.Thread(target=self._run, args=(name, body), daemon=True, name=name))
            self.roles[name] = role
            role.thread.start()
        return dict.fromkeys(self.roles, 0)

    def _run(self, name: str, body: Callable[[StopFlag], object]) -> None:
        role = self.roles[name]
        try:
            role.result = body(role.stop)
        except BaseException as exc:  # noqa: BLE001 - recorded for exited(), as a process's exit code would be
            role.error = exc
        finally:
            role.done.set()

    def kill(self, name: str) -> None:
        self.roles[name].stop.set("killed")

    def exited(self) -> list[Exited]:
        return [Exited(r.name, 1 if r.error else 0, str(r.error)) for r in self.roles.values() if r.done.is_set()]

    def stop_all(self, grace: float, step: float = 1.2) -> dict[str, str]:
        deadline = time.monotonic() + grace
        for role in self.roles.values():
            role.done.wait(max(0.0, deadline - time.monotonic()))
        how = {}
        for role in self.roles.values():
            ended_by_itself = role.done.is_set()
            role.stop.set("stopped by the launcher")
            role.thread.join(timeout=10.0)
            how[role.name] = "exited" if ended_by_itself else "stopped"
        return how
