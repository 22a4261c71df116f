"""The publishing step of one agent tick, shared by the agent node (a batch of one) and the lockstep
runner (a batch of every observer), as they share :func:`agents.core.agent_step`: the header of the
tick, Y_i as the robot's message faults make it, and the alarm changes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zenfdi.agents.core import AgentOutputs
from zenfdi.agents.message_faults import published_y
from zenfdi.scenario import MessageFault
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header


def alarm_changes(
    header: Header, raised: np.ndarray, cleared: np.ndarray, residuals: np.ndarray, thresholds: np.ndarray
) -> list[msg.AlarmChange]:
    """One observer's alarm messages of a tick: ``raised``, ``cleared`` (N,) bool masks, ``residuals``,
    ``thresholds`` (N,) m; raises first, by target."""
    changes = []
    for mask, up in ((raised, True), (cleared, False)):
        if mask.any():
            changes += [
                msg.AlarmChange(
                    header, target=int(k) + 1, raised=up, residual=float(residuals[k]), threshold=float(thresholds[k])
                )
                for k in np.flatnonzero(mask)
            ]
    return changes


@dataclass
class Sender:
    """What one agent keeps between its ticks to publish them: its sequence number, its message
    faults (added and ended at run time too), the Y they hold frozen, and how many Y it has sent."""

    robot: int
    faults: list[MessageFault]
    frozen_y: dict[int, np.ndarray]
    seq: int = 0
    published: int = 0

    def tick(
        self, out: AgentOutputs, row: int, t: float, wall: float, send_y: bool = True
    ) -> tuple[Header, np.ndarray | None, list[msg.AlarmChange]]:
        """Row ``row`` of a batch's outputs at run time ``t``: the tick's header (the next sequence
        number), the Y to send (None: silent, or ``send_y`` false for a tick stepped late, which
        publishes no Y) counted as sent, and the alarm changes to publish."""
        self.seq += 1
        header = Header(self.robot, self.seq, t, wall)
        y: np.ndarray | None = None
        if send_y:
            y = out.y[row]
            if self.faults:
                y, self.frozen_y = published_y(out.y[row], self.faults, t, self.frozen_y)
            if y is not None:
                self.published += 1
        alarms = (
            []
            if out.quiet
            else alarm_changes(header, out.raised[row], out.cleared[row], out.residuals[row], out.thresholds[row])
        )
        return header, y, alarms
