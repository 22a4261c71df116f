"""Network impairments of a scenario: settings of each directed link j -> i, applied at the receiver i."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import ConfigDict, Field, StrictInt, field_validator, model_validator

from zenfdi.scenario.base import MAX_DELAY, MAX_DURATION, Strict

Delay = Annotated[float, Field(ge=0.0, le=MAX_DELAY)]  # s: a message older than a minute is a lost message
Time = Annotated[float, Field(ge=0.0, le=MAX_DURATION)]  # s


class Jitter(Strict):
    """Random extra delay per message: ``uniform`` on [0, scale], ``exponential`` with mean scale,
    ``normal`` |N(0, scale)| (half-normal)."""

    kind: Literal["none", "uniform", "exponential", "normal"] = "none"
    scale: Delay = 0.0  # s


class BurstLoss(Strict):
    """Gilbert-Elliott: a two-state Markov chain per link, stepped once per message."""

    p_good_to_bad: float = Field(ge=0.0, le=1.0)
    p_bad_to_good: float = Field(gt=0.0, le=1.0)
    loss_good: float = Field(default=0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(default=1.0, ge=0.0, le=1.0)


class LinkSettings(Strict):
    """Impairment of one directed link j -> i, applied at the receiver i."""

    delay: Delay = 0.0  # s, fixed
    jitter: Jitter = Jitter()
    loss: float = Field(default=0.0, ge=0.0, le=1.0)  # Bernoulli, per message
    burst: BurstLoss | None = None  # Gilbert-Elliott, on top of loss
    duplicate: float = Field(default=0.0, ge=0.0, le=1.0)  # probability a message is delivered twice
    reorder: float = Field(default=0.0, ge=0.0, le=1.0)  # probability a message is held back...
    reorder_delay: Delay = 0.05  # s ...by this much more, so that later ones overtake it

    def impaired(self) -> bool:
        return bool(self.delay or self.jitter.scale or self.loss or self.burst or self.duplicate or self.reorder)


class LinkOverride(LinkSettings):
    """The settings of one link ``from -> to``, overriding the default."""

    source: StrictInt = Field(alias="from")
    target: StrictInt = Field(alias="to")
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)


def _window(start: float, end: float | None, what: str = "end") -> None:
    if end is not None and end <= start:
        raise ValueError(f"{what}: expected a time after start={start} but found {end}")


class LinkDown(Strict):
    """A link ``from -> to`` cut from ``start`` to ``end``."""

    source: StrictInt = Field(alias="from")
    target: StrictInt = Field(alias="to")
    start: Time
    end: Time | None = None
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ordered(self) -> LinkDown:
        _window(self.start, self.end)
        return self


class Partition(Strict):
    """Robots in different groups cannot hear each other between start and end (both ways)."""

    groups: list[list[StrictInt]]
    start: Time
    end: Time | None = None

    @field_validator("groups")
    @classmethod
    def _disjoint(cls, groups: list[list[int]]) -> list[list[int]]:
        if len(groups) < 2 or not all(groups):
            sizes = [len(group) for group in groups]
            raise ValueError(f"expected at least 2 groups of robots, none empty, but found sizes {sizes}")
        robots = [robot for group in groups for robot in group]
        if len(set(robots)) != len(robots):
            raise ValueError(f"expected each robot in one group at most but found {robots}")
        return groups

    @model_validator(mode="after")
    def _possible(self) -> Partition:
        _window(self.start, self.end)
        return self


class SwitchingArc(Strict):
    """An arc [j, i] present only during the listed [start, end] windows (absent otherwise)."""

    arc: tuple[StrictInt, StrictInt]
    present: list[tuple[Time, Time]]

    @model_validator(mode="after")
    def _ordered(self) -> SwitchingArc:
        for start, end in self.present:
            _window(start, end, "present")
        return self


class Network(Strict):
    """The emulated network: default link settings, overrides, cuts, partitions, switching arcs."""

    default: LinkSettings = LinkSettings()
    links: list[LinkOverride] = []
    down: list[LinkDown] = []
    partitions: list[Partition] = []
    switching: list[SwitchingArc] = []
    neighbour_timeout: Annotated[float, Field(gt=0.0, le=MAX_DELAY)] | None = None  # s: leave out Y_j older than this

    def settings(self, source: int, target: int) -> LinkSettings:
        for override in self.links:
            if override.source == source and override.target == target:
                return LinkSettings(**override.model_dump(exclude={"source", "target"}))
        return self.default
