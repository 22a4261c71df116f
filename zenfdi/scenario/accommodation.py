"""What the team does once it has isolated a fault (``accommodation:`` of a scenario; docs/accommodation.md).

``none`` (the default) changes nothing: alarms are only recorded. ``exclude`` removes a robot the team
agrees is faulty from every agent's graph, observer and formation. ``compensate`` has a flagged robot
estimate its own additive fault and subtract it from its command. ``both`` compensates first and
excludes a robot whose flags outlive the compensation's grace time.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from zenfdi.scenario.base import MAX_DURATION, MAX_LENGTH, Strict


class Compensation(Strict):
    """The flagged robot's estimator of its own additive fault phi (docs/accommodation.md, "compensation").

    A critically damped observer of the drift of the robot's own measured y (``y_dot = phi + eta``):
    ``z' = phi_hat + 2 w (y_m - z)``, ``phi_hat' = w^2 (y_m - z)``. The estimate is frozen once it has
    moved less than ``tolerance`` over the last ``window`` s (and at least ``settle`` s after its
    start), so that a second fault is not absorbed by it.
    """

    bandwidth: float = Field(default=1.0, gt=0.0, le=100.0)  # w, rad/s
    settle: float = Field(default=6.0, ge=0.0, le=MAX_DURATION)  # s, least time before the estimate freezes
    window: float = Field(default=2.0, gt=0.0, le=MAX_DURATION)  # s
    tolerance: float = Field(default=0.01, gt=0.0, le=MAX_LENGTH)  # m/s
    limit: float = Field(default=1.0, gt=0.0, le=MAX_LENGTH)  # m/s, largest |phi_hat| (a saturation)
    give_up: float = Field(default=10.0, gt=0.0, le=MAX_DURATION)  # s: not settled by then, it cannot compensate
    grace: float = Field(default=15.0, ge=0.0, le=MAX_DURATION)  # s: with ``both``, extra hold before exclusion


class Accommodation(Strict):
    """``mode`` and the team decision's parameters (docs/accommodation.md, "the team decision")."""

    mode: Literal["none", "exclude", "compensate", "both"] = "none"
    # votes of observers other than the target needed; None: a majority of those still in the team
    quorum: int | None = Field(default=None, ge=1)
    hold: float = Field(default=1.0, ge=0.0, le=MAX_DURATION)  # s a vote's flag must have held
    commit_lag: float = Field(default=0.5, ge=0.0, le=MAX_DURATION)  # s from a quorum to the switch
    vote_every: int = Field(default=5, ge=1, le=10_000)  # agent ticks between two vote messages
    on_disconnect: Literal["halt"] = "halt"  # what the team does if an exclusion would cut the graph
    compensation: Compensation = Compensation()

    @model_validator(mode="before")
    @classmethod
    def _mode_alone(cls, value: Any) -> Any:
        """``accommodation: both`` is short for ``accommodation: {mode: both}``."""
        return {"mode": value} if isinstance(value, str) else value

    @property
    def excludes(self) -> bool:
        return self.mode in ("exclude", "both")

    @property
    def compensates(self) -> bool:
        return self.mode in ("compensate", "both")
