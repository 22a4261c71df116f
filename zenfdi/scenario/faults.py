"""Fault entries of a scenario: when each acts (:meth:`FaultWindow.active`) and what it is.

Three families, acting in three places:
- actuator faults (``additive``, ``stop``, ``ramp``, ``intermittent``, ``effectiveness``): the plant adds
  ``phi`` to the robot's input (1);
- measurement faults (``pose_bias``, ``frozen_pose``): the plant corrupts the measured pose it sends;
- message faults (``frozen_y``, ``biased_y``, ``silent``): the faulty robot's agent corrupts the Y it
  publishes.
"""

from __future__ import annotations

from typing import Annotated, Literal, overload

import numpy as np
from pydantic import Field, StrictInt, model_validator

from zenfdi.scenario.base import MAX_DURATION, Strict, Vector


class FaultWindow(Strict):
    """When a fault acts on a robot: from ``start`` to ``end`` (None: to the end of the run)."""

    robot: StrictInt  # 1-based (a bool or a numeric string is not a robot)
    start: float = Field(ge=0.0, le=MAX_DURATION)  # s
    end: float | None = Field(default=None, gt=0.0, le=MAX_DURATION)  # s; None: lasts to the end of the run

    @model_validator(mode="after")
    def _window(self) -> FaultWindow:
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end: expected a time after start={self.start} but found {self.end}")
        return self

    @overload
    def active(self, t: float) -> bool: ...
    @overload
    def active(self, t: np.ndarray) -> np.ndarray: ...
    def active(self, t: float | np.ndarray) -> bool | np.ndarray:
        """Whether the fault acts at run time ``t`` s, ``start <= t < end``: a bool for a time, (S,) bool
        for times (S,) s (one expression for both, so the plant's batches and a single tick agree)."""
        return (self.start <= t) & (t < self.stop_time)

    @property
    def stop_time(self) -> float:
        """``end``, or infinity for a fault that lasts to the end of the run."""
        return float("inf") if self.end is None else self.end


class AdditiveFault(FaultWindow):
    """Constant additive actuator fault ``phi`` (m/s) in (1)."""

    kind: Literal["additive"]
    vector: Vector


class StopFault(FaultWindow):
    """The robot does not move: null input, ``phi = -u``."""

    kind: Literal["stop"]


class RampFault(FaultWindow):
    """Drift: ``phi(t) = rate (t - start)``, rate in m/s^2."""

    kind: Literal["ramp"]
    rate: Vector


class IntermittentFault(FaultWindow):
    """Additive ``vector`` during the first ``on`` s of every ``period`` s from start."""

    kind: Literal["intermittent"]
    vector: Vector
    period: float = Field(gt=0.0, le=MAX_DURATION)
    on: float = Field(gt=0.0, le=MAX_DURATION)

    @model_validator(mode="after")
    def _duty(self) -> IntermittentFault:
        if self.on >= self.period:
            raise ValueError(f"on: expected less than period={self.period} but found {self.on}")
        return self


class EffectivenessFault(FaultWindow):
    """Loss of effectiveness: the robot moves with ``factor u`` (0 <= factor < 1), ``phi = (factor - 1) u``."""

    kind: Literal["effectiveness"]
    factor: float = Field(ge=0.0, lt=1.0)


class PoseBiasFault(FaultWindow):
    """Measurement fault: the robot's measured pose is off by ``vector`` m."""

    kind: Literal["pose_bias"]
    vector: Vector


class FrozenPoseFault(FaultWindow):
    """Measurement fault: the robot's measured pose stays what it was at the fault's start."""

    kind: Literal["frozen_pose"]


class FrozenYFault(FaultWindow):
    """Message fault: the agent keeps publishing the Y it had at the fault's start."""

    kind: Literal["frozen_y"]


class BiasedYFault(FaultWindow):
    """Message fault: the agent adds ``vector`` m to block ``block`` (a robot) of the Y it publishes."""

    kind: Literal["biased_y"]
    vector: Vector
    block: StrictInt


class SilentFault(FaultWindow):
    """Message fault: the agent stops publishing Y (it still commands its robot)."""

    kind: Literal["silent"]


Fault = Annotated[
    AdditiveFault
    | StopFault
    | RampFault
    | IntermittentFault
    | EffectivenessFault
    | PoseBiasFault
    | FrozenPoseFault
    | FrozenYFault
    | BiasedYFault
    | SilentFault,
    Field(discriminator="kind"),
]
ActuatorFault = AdditiveFault | StopFault | RampFault | IntermittentFault | EffectivenessFault
MeasurementFault = PoseBiasFault | FrozenPoseFault
MessageFault = FrozenYFault | BiasedYFault | SilentFault

ACTUATOR_FAULT_TYPES = (AdditiveFault, StopFault, RampFault, IntermittentFault, EffectivenessFault)
MEASUREMENT_FAULT_TYPES = (PoseBiasFault, FrozenPoseFault)
MESSAGE_FAULT_TYPES = (FrozenYFault, BiasedYFault, SilentFault)

ACTUATOR_FAULTS = ("additive", "stop", "ramp", "intermittent", "effectiveness")
MEASUREMENT_FAULTS = ("pose_bias", "frozen_pose")
MESSAGE_FAULTS = ("frozen_y", "biased_y", "silent")
