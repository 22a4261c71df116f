"""A campaign's spec (``zenfdi campaign FILE``): a base scenario and a grid of sweeps x seeds, every
run built and validated (:func:`load_campaign`) before the first one starts, and where each run goes.
The runner, the cluster and the report all read it; it imports none of them."""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PositiveFloat, StrictInt, ValidationError, model_validator

from zenfdi.errors import ScenarioError, ZenfdiError
from zenfdi.orchestrator.run.preflight import preflight
from zenfdi.scenario import Scenario, Strict, read_yaml, scenario_from_dict, set_dotted
from zenfdi.validation import describe_validation_error

log = logging.getLogger(__name__)


class CampaignInterrupted(ZenfdiError):  # noqa: N818 - an interruption the user asked for, not an error
    """Ctrl-C during a campaign: finished runs are kept."""


MAX_CAMPAIGN_RUNS = 10_000  # runs in a grid (points x seeds): each is validated before the first starts
ANNOUNCED_RUNS = 100  # from this many runs in a grid, the validation is announced (it takes seconds)


class CampaignSpec(Strict):
    """The campaign file: its name, base scenario, runner, seeds, sweeps, variants, fixed overrides and
    the threshold multipliers of the margin sweep."""

    name: str
    base: str  # scenario file, relative to the campaign file
    runner: Literal["emulator", "lockstep"] = "lockstep"
    seeds: list[StrictInt] = Field(default=[0], min_length=1)
    sweep: dict[str, list[Any]] = {}  # dotted scenario field -> values; the grid is their product
    variants: dict[str, dict[str, Any]] = {}  # name -> dotted overrides: one more axis of the grid, "variant"
    set: dict[str, Any] = {}  # fixed overrides of the base scenario
    margins: list[PositiveFloat] = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]  # threshold multipliers for the margin sweep

    @model_validator(mode="after")
    def _possible(self) -> CampaignSpec:
        repeated = sorted({seed for seed in self.seeds if self.seeds.count(seed) > 1})
        if repeated:
            raise ValueError(f"seeds: expected distinct seeds but found {', '.join(map(str, repeated))} twice or more")
        for where, keys in (("sweep", self.sweep), ("set", self.set)):
            if "seed" in keys:
                raise ValueError(f"{where}.seed: the seeds of a campaign are its `seeds:` list, expected there")
        for name, overrides in self.variants.items():
            if "seed" in overrides:
                raise ValueError(f"variants.{name}.seed: the seeds of a campaign are its `seeds:` list, expected there")
        size = math.prod(len(values) for values in self.sweep.values()) * max(1, len(self.variants)) * len(self.seeds)
        if size > MAX_CAMPAIGN_RUNS:
            raise ValueError(f"sweep: expected at most {MAX_CAMPAIGN_RUNS} runs in the grid but found {size}")
        return self


@dataclass(frozen=True)
class Run:
    """One run of the grid: its point, the swept values, its seed and its validated scenario."""

    point: int
    params: dict[str, Any]
    seed: int
    scenario: Scenario

    @property
    def name(self) -> str:
        label = "_".join(f"{key.rsplit('.', 1)[-1]}={value}" for key, value in self.params.items())
        safe = "".join(c if c.isalnum() or c in "=._-" else "-" for c in label)[:80]
        return f"p{self.point:02d}" + (f"-{safe}" if safe else "")


def load_campaign(path: Path, runner: str | None = None) -> tuple[CampaignSpec, list[Run]]:
    """Read the campaign and build (and validate) every run before anything runs, for ``runner``
    (default: the campaign's own), with the checks of a real start (:func:`preflight`)."""
    if runner not in (None, "emulator", "lockstep"):
        raise ScenarioError(f"runner: expected emulator or lockstep but found {runner!r}")
    data = read_yaml(path)
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"campaign {describe_validation_error(exc, CampaignSpec)}") from None
    base_path = (path.parent / spec.base).resolve()
    base = read_yaml(base_path)
    for dotted, value in spec.set.items():
        base = set_dotted(base, dotted, value)
    for dotted, values in spec.sweep.items():
        if not values:
            raise ScenarioError(f"sweep.{dotted}: expected a non-empty list of values but found []")
    axes = {**({"variant": list(spec.variants)} if spec.variants else {}), **spec.sweep}
    fields = list(axes)
    points = math.prod(len(values) for values in axes.values())
    if points * len(spec.seeds) >= ANNOUNCED_RUNS:
        seeds = len(spec.seeds)
        log.info("campaign %s: %d points x %d seeds; checking every run before the first", spec.name, points, seeds)
    runs: list[Run] = []
    for point, combination in enumerate(itertools.product(*(axes[f] for f in fields))):
        params = dict(zip(fields, combination, strict=True))
        data_point = base
        for dotted, value in params.items():
            overrides = spec.variants[value].items() if dotted == "variant" else [(dotted, value)]
            for field, setting in overrides:
                data_point = set_dotted(data_point, field, setting)
        for seed in spec.seeds:
            try:
                scenario = scenario_from_dict(set_dotted(data_point, "seed", seed), base_dir=base_path.parent)
                preflight(scenario, "emulator" if (runner or spec.runner) == "emulator" else "lockstep")
            except ZenfdiError as exc:
                where = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "the base scenario"
                raise ScenarioError(f"sweep ({where}): {exc}") from None
            runs.append(Run(point=point, params=params, seed=seed, scenario=scenario))
    return spec, runs


def run_dir(out: Path, run: Run) -> Path:
    return out / "runs" / run.name / f"seed-{run.seed}"


def temporary_run_dir(out: Path, run: Run) -> Path:
    """Where a run is written until it is complete, then renamed to :func:`run_dir`."""
    return out / "runs" / run.name / f".tmp-seed-{run.seed}"


def interruption(runs: list[Run], out: Path) -> CampaignInterrupted:
    done = sum((run_dir(out, r) / "summary.json").exists() for r in runs)
    return CampaignInterrupted(
        f"interrupted: {done} of {len(runs)} runs are finished and kept; rerun the same command to resume"
    )
