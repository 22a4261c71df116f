"""Every Zenoh key expression of a run, built in one place: ``zenfdi/<run>/...``.

Robot numbers in keys are 1-based. Control keys sit under ``@ctl`` so that no wildcard a robot may
declare (``robot/*/y``) matches them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from zenfdi.errors import RunError

_RUN_ID = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")


def check_run_id(run: str) -> str:
    """A run id is a single key chunk that no shell or argument parser misreads."""
    if not _RUN_ID.match(run):
        raise RunError(
            f"run id: expected 1-64 of letters, digits, '_', '.', '-', starting with a letter, digit or '_', "
            f"but found {run!r}"
        )
    return run


def run_id_from(name: str) -> str:
    """A valid run id made from a scenario name (any other character becomes '-')."""
    safe = re.sub(r"[^A-Za-z0-9_.-]", "-", name).lstrip("-.") or "run"
    return safe[:64]


@dataclass(frozen=True)
class Keys:
    """Every Zenoh key of one run, under ``zenfdi/<run>``."""

    run: str

    @property
    def root(self) -> str:
        return f"zenfdi/{self.run}"

    def y(self, robot: int) -> str:
        return f"{self.root}/robot/{robot}/y"

    def votes(self, robot: int) -> str:
        """Robot ``robot``'s vote book (accommodation): read by its out-neighbours, as its Y."""
        return f"{self.root}/robot/{robot}/votes"

    def pose(self, robot: int) -> str:
        return f"{self.root}/robot/{robot}/pose"

    def recovery_request(self, sender: int, asker: int) -> str:
        """Where robot ``asker`` asks robot ``sender`` again for Y it missed (recovery, docs/recovery.md)."""
        return f"{self.root}/robot/{sender}/ask/{asker}"

    def recovered(self, sender: int, asker: int) -> str:
        """Where robot ``sender`` sends robot ``asker`` the Y it asked for again."""
        return f"{self.root}/robot/{sender}/resend/{asker}"

    def cmd(self, robot: int) -> str:
        return f"{self.root}/robot/{robot}/cmd"

    def alarm(self, robot: int) -> str:
        return f"{self.root}/alarm/{robot}"

    def link_alarm(self, robot: int) -> str:
        """Observer ``robot``'s communication alarms: a neighbour's Y (or its pose) older than the age bound."""
        return f"{self.root}/link_alarm/{robot}"

    def telemetry(self, robot: int) -> str:
        return f"{self.root}/telemetry/{robot}"

    def stats(self, robot: int) -> str:
        return f"{self.root}/stats/{robot}"

    @property
    def alarms(self) -> str:
        return f"{self.root}/alarm/*"

    @property
    def link_alarms(self) -> str:
        return f"{self.root}/link_alarm/*"

    @property
    def telemetries(self) -> str:
        return f"{self.root}/telemetry/*"

    @property
    def all_stats(self) -> str:
        return f"{self.root}/stats/*"

    @property
    def plant_telemetry(self) -> str:
        return f"{self.root}/plant/telemetry"

    @property
    def plant_events(self) -> str:
        return f"{self.root}/plant/event"

    @property
    def plant_stats(self) -> str:
        return f"{self.root}/plant/stats"

    @property
    def start(self) -> str:
        return f"{self.root}/@ctl/start"

    @property
    def stop(self) -> str:
        return f"{self.root}/@ctl/stop"

    @property
    def controls(self) -> str:
        """Every control key a process listens to (start, stop, fault, link), in one subscription."""
        return f"{self.root}/@ctl/*"

    @property
    def inject(self) -> str:
        return f"{self.root}/@ctl/inject"

    @property
    def fault_control(self) -> str:
        return f"{self.root}/@ctl/fault"

    @property
    def link_control(self) -> str:
        return f"{self.root}/@ctl/link"

    @property
    def scenario(self) -> str:
        return f"{self.root}/@ctl/scenario"

    def alive_agent(self, robot: int) -> str:
        return f"{self.root}/@alive/agent/{robot}"

    @property
    def alive_plant(self) -> str:
        return f"{self.root}/@alive/plant"

    @property
    def alive_ros2(self) -> str:
        """The ROS 2 adapter's (``zenfdi ros2``)."""
        return f"{self.root}/@alive/ros2"

    @property
    def alive_orchestrator(self) -> str:
        return f"{self.root}/@alive/orchestrator"

    @property
    def alive_any(self) -> str:
        """Every liveliness token of the run (the orchestrator watches them all)."""
        return f"{self.root}/@alive/**"

    @property
    def everything(self) -> tuple[str, ...]:
        """Key expressions that together cover every key of the run: ``**`` never matches an ``@`` chunk."""
        return (f"{self.root}/**", f"{self.root}/@ctl/**", f"{self.root}/@alive/**")


def robot_of(key: str) -> int | None:
    """The robot number that ends a key such as ``.../alarm/3``; None when it is not a number."""
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isdigit() else None


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh-style matching: ``*`` is one chunk, ``**`` any number; wildcards never match ``@`` chunks."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(
            _match(rest, chunks[i:]) for i in range(len(chunks) + 1) if not any(c.startswith("@") for c in chunks[:i])
        )
    if not chunks:
        return False
    if head == "*":
        return not chunks[0].startswith("@") and _match(rest, chunks[1:])
    return head == chunks[0] and _match(rest, chunks[1:])
