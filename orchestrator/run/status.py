"""The live status of an emulator run: what a user wants to know between start-up and the final
table. On a terminal, a line on stderr rewritten in place twice a second; anywhere else (CI, ``tee``,
a log file, a campaign) a progress line logged every few seconds, so that a long run is never silent."""

from __future__ import annotations

import datetime as dt
import logging
import sys
from collections.abc import Mapping
from typing import TextIO

UPDATE_EVERY = 0.5  # s between rewrites of the line on a terminal
LOG_EVERY = 5.0  # s between progress lines when stderr is not a terminal

log = logging.getLogger(__name__)


def status_text(
    t: float,
    duration: float,
    flagged: Mapping[int, int],
    late: int,
    link_alarms: int,
    alive: int,
    expected: int,
    raised: int | None = None,
) -> str:
    """``t 12.3/60.0 s | flagged: 3 by 5, 2 by 1 | alarms raised 7 | late ticks 0 | link alarms 0 |
    alive 6/6``; ``flagged`` maps a robot to the number of observers whose alarm on it is up now,
    ``raised`` counts the robot alarms raised so far (left out when None), ``late`` the agents' ticks
    stepped late so far."""
    alarms = ", ".join(f"{robot} by {count}" for robot, count in sorted(flagged.items()) if count) or "none"
    so_far = "" if raised is None else f" | alarms raised {raised}"
    return (
        f"t {t:6.1f}/{duration:.1f} s | flagged: {alarms}{so_far} | late ticks {late} | "
        f"link alarms {link_alarms} | alive {alive}/{expected}"
    )


CLOCK = "%Y-%m-%d %H:%M:%S.%f"
START_LOG = r"t = 0 at (\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3})"  # the orchestrator's start line


def clock(wall: float, date: bool = True) -> str:
    """A wall-clock time as a person reads it: ``2026-12-18 21:03:12.470`` (local time, ms), or
    without the date."""
    text = dt.datetime.fromtimestamp(wall).strftime(CLOCK)[:-3]
    return text if date else text.split(" ", 1)[1]


def wall_of(text: str) -> float:
    """The Unix time of a :func:`clock` text with its date (scripts reading the start line)."""
    return dt.datetime.strptime(text, CLOCK).timestamp()


class StatusLine:
    """The run's status on ``stream`` (default stderr): rewritten in place on a terminal, else logged
    as a line every :data:`LOG_EVERY` s."""

    def __init__(self, stream: TextIO | None = None, log_every: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = UPDATE_EVERY if self.enabled else LOG_EVERY if log_every is None else log_every
        self._last = -float("inf")
        self._shown = False

    def due(self, now: float) -> bool:
        return now - self._last >= self.every

    def show(self, text: str, now: float) -> None:
        self._last = now
        if not self.enabled:
            log.info("%s", " ".join(text.split()))
            return
        self._shown = True
        self.stream.write("\r\x1b[2K" + text)
        self.stream.flush()

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
