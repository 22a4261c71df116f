"""Out: what the team knows, as ROS 2 topics under the scenario's namespace (default ``/zenfdi``).

For each robot i, from its telemetry batches (every ``emulator.telemetry_every`` ticks) and its alarm
changes:

- ``<ns>/robot_<i>/estimate``, ``geometry_msgs/msg/PoseArray``: x_hat, observer i's estimate of
  every robot's position (the batch's newest tick), stamped at that tick;
- ``<ns>/robot_<i>/diagnostics``, ``diagnostic_msgs/msg/DiagnosticArray``: one status per monitored
  robot k, ERROR while observer i's alarm on k is raised, WARN while the residual is above the
  threshold but no alarm is (yet) raised, else OK, with ``residual``, ``threshold`` (m) and ``t`` (s)
  as key/values;
- ``<ns>/robot_<i>/alarms``, ``diagnostic_msgs/msg/DiagnosticArray``: each alarm as it is raised
  (ERROR) or cleared (OK), one status.
"""

from __future__ import annotations

import math

import numpy as np

from zenfdi.bus import Bus, Subscription
from zenfdi.ros2.adapter.ros import RosNode, RosPublisher
from zenfdi.ros2.messages import (
    DIAGNOSTIC_ARRAY,
    ERROR,
    OK,
    POSE_ARRAY,
    WARN,
    Status,
    encode_diagnostics,
    encode_pose_array,
)
from zenfdi.ros2.topics import out_topics
from zenfdi.scenario import Scenario
from zenfdi.stats import DropCounter
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys
from zenfdi.wire.receive import decode_or_drop, decoded


def number(value: float) -> str:
    return f"{value:.6g}" if math.isfinite(value) else str(value)


def level(raised: bool, residual: float, threshold: float) -> int:
    if raised:
        return ERROR
    return WARN if residual > threshold else OK


TEXT = {ERROR: "fault alarm raised", WARN: "residual above threshold", OK: "ok"}  # a state's status message


class Outlet:
    """Subscribes to every robot's telemetry and alarms on the run's bus and publishes them on the ROS
    2 side; :meth:`drain` does the work (the adapter's loop calls it)."""

    def __init__(
        self, bus: Bus, ros: RosNode, scenario: Scenario, keys: Keys, drops: DropCounter, start_wall: float = 0.0
    ) -> None:
        self.count = count = scenario.robots.count
        self.node_name, self.frame = scenario.ros2.node, scenario.plant.team.frame
        self.drops, self.start_wall = drops, start_wall
        self.raised = np.zeros((count, count), bool)  # [observer, target]
        self._expect = {i: msg.Expect.robot(count, i) for i in range(1, count + 1)}
        self._telemetry: dict[int, Subscription] = {}
        self._alarms: dict[int, Subscription] = {}
        self._out: dict[int, dict[str, RosPublisher]] = {}
        # per observer i, per monitored robot k (index k - 1): the status's name and hardware id, made once
        self._names = {
            i: [f"{self.node_name}: observer {i} on robot {k}" for k in range(1, count + 1)] for i in self._expect
        }
        self._hardware = [f"robot_{k}" for k in range(1, count + 1)]
        for i in range(1, count + 1):
            self._telemetry[i] = bus.subscribe(keys.telemetry(i), depth=8, stamped=False)
            self._alarms[i] = bus.subscribe(keys.alarm(i), depth=256, stamped=False)
            topics = out_topics(scenario.ros2.namespace, i)
            self._out[i] = {
                "estimate": ros.publisher(topics["estimate"], POSE_ARRAY),
                "diagnostics": ros.publisher(topics["diagnostics"], DIAGNOSTIC_ARRAY),
                "alarms": ros.publisher(topics["alarms"], DIAGNOSTIC_ARRAY),
            }
        self.published = 0

    def stamp_ns(self, t: float) -> int:
        return round((self.start_wall + t) * 1e9)

    def drain(self) -> None:
        for i in range(1, self.count + 1):
            for _key, change, _ in decoded(
                msg.AlarmChange, self._alarms[i].drain(), self._expect[i], self.drops, "alarm"
            ):
                self._alarm(i, change)
            batches = self._telemetry[i].drain()
            if batches:
                newest = decode_or_drop(msg.AgentTelemetry, batches[-1][1], self._expect[i], self.drops, "telemetry")
                if newest is not None:
                    self._state(i, newest)

    def _status(self, i: int, k: int, lvl: int, text: str, residual: float, threshold: float, t: float) -> Status:
        values = (("residual", number(residual)), ("threshold", number(threshold)), ("t", number(t)))
        return Status(lvl, self._names[i][k - 1], text, self._hardware[k - 1], values)

    def _alarm(self, i: int, change: msg.AlarmChange) -> None:
        k, t = change.target, change.header.t
        if not 1 <= k <= self.count:
            self.drops.drop("alarm", f"expected a target 1..{self.count} but found {k}")
            return
        self.raised[i - 1, k - 1] = change.raised
        text = "fault alarm raised" if change.raised else "fault alarm cleared"
        status = self._status(i, k, ERROR if change.raised else OK, text, change.residual, change.threshold, t)
        self._out[i]["alarms"].publish(encode_diagnostics(self.stamp_ns(t), [status]))
        self.published += 1

    def _state(self, i: int, batch: msg.AgentTelemetry) -> None:
        t = float(batch.time[-1])
        stamp = self.stamp_ns(t)
        self._out[i]["estimate"].publish(encode_pose_array(stamp, self.frame, batch.x_hat[-1]))
        at = number(t)
        statuses = []
        rows = zip(batch.residual[-1].tolist(), batch.threshold[-1].tolist(), self.raised[i - 1].tolist(), strict=True)
        for name, hardware, (residual, threshold, raised) in zip(self._names[i], self._hardware, rows, strict=True):
            lvl = level(raised, residual, threshold)
            values = (("residual", number(residual)), ("threshold", number(threshold)), ("t", at))
            statuses.append(Status(lvl, name, TEXT[lvl], hardware, values))
        self._out[i]["diagnostics"].publish(encode_diagnostics(stamp, statuses))
        self.published += 2
