"""The live status line of an emulator run: what a user watching a terminal wants to know between
start-up and the final table. Written to stderr and rewritten in place; silent when stderr is not a
terminal (campaigns, scripts, CI)."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import TextIO

UPDATE_EVERY = 0.5  # s


def status_text(
    t: float, duration: float, flagged: Mapping[int, int], missed: int, link_alarms: int, alive: int, expected: int
) -> str:
    """``t 12.3/60.0 s | flagged: 3 by 5, 2 by 1 | missed ticks 0 | link alarms 0 | alive 6/6``;
    ``flagged`` maps a robot to the number of observers whose alarm on it is up now."""
    alarms = ", ".join(f"{robot} by {count}" for robot, count in sorted(flagged.items()) if count) or "none"
    return (
        f"t {t:6.1f}/{duration:.1f} s | flagged: {alarms} | missed ticks {missed} | "
        f"link alarms {link_alarms} | alive {alive}/{expected}"
    )


class StatusLine:
    """The live status line of a run on a terminal (nothing when the stream is not one)."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -float("inf")
        self._shown = False

    def due(self, now: float) -> bool:
        return self.enabled and now - self._last >= UPDATE_EVERY

    def show(self, text: str, now: float) -> None:
        if not self.enabled:
            return
        self._last = now
        self._shown = True
        self.stream.write("\r\x1b[2K" + text)
        self.stream.flush()

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
