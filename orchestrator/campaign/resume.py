"""Resuming a campaign only with runs it would make again: the same runner, the same resolved scenario
for every finished run, and the same zenfdi release. A folder that holds anything else is refused in
one line before anything runs, so that a report never mixes runs of two runners or two campaigns.

What a campaign folder was made with is in ``DIR/campaign.yaml`` (the campaign as run, with
``runner`` and ``zenfdi``); each finished run's resolved scenario is its ``scenario.yaml``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path, PurePath
from typing import Any

import yaml

from zenfdi import __version__
from zenfdi.errors import ScenarioError
from zenfdi.scenario import Scenario


def comparable(data: dict[str, Any]) -> dict[str, Any]:
    """A resolved scenario as compared on resume: the calibration file by its name, so that a campaign
    folder moved with its checkout still resumes."""
    thresholds = dict(data.get("thresholds") or {})
    if isinstance(thresholds.get("calibration"), str):
        thresholds["calibration"] = PurePath(thresholds["calibration"]).name
    return {**data, "thresholds": thresholds}


def check_resume(
    out: Path, runner: str, scenarios: Sequence[tuple[Path, Scenario]], finished: Callable[[Path], bool]
) -> None:
    """Refuse (:class:`ScenarioError`, one line) to resume into ``out`` when what is there was made
    otherwise. ``scenarios``: each run's folder and the scenario it would run now; ``finished``
    tells a finished run folder."""
    done = [(folder, scenario) for folder, scenario in scenarios if finished(folder)]
    if not done:
        return
    recorded = out / "campaign.yaml"
    before: dict[str, Any] = {}
    if recorded.is_file():
        loaded = yaml.safe_load(recorded.read_text())
        before = loaded if isinstance(loaded, dict) else {}
    other = before.get("runner")
    if other is not None and other != runner:
        raise ScenarioError(
            f"--out {out}: expected a folder of {runner} runs to resume but found {len(done)} {other} runs "
            f"(use another --out, or --runner {other} to resume them)"
        )
    release = before.get("zenfdi")
    if release is not None and release != __version__:
        raise ScenarioError(
            f"--out {out}: expected runs of zenfdi {__version__} to resume but found runs of zenfdi {release} "
            "(use another --out)"
        )
    for folder, scenario in done:
        path = folder / "scenario.yaml"
        ran = yaml.safe_load(path.read_text()) if path.is_file() else None
        if not isinstance(ran, dict) or comparable(ran) != comparable(scenario.model_dump(mode="json")):
            raise ScenarioError(
                f"--out {out}: expected the runs of this campaign but {folder.relative_to(out)} ran another "
                "scenario (the campaign or its base scenario changed since; use another --out)"
            )


def recorded_campaign(spec: dict[str, Any], runner: str) -> str:
    """``DIR/campaign.yaml``: the campaign as run, with the runner and the zenfdi release."""
    return yaml.safe_dump({**spec, "runner": runner, "zenfdi": __version__}, sort_keys=False)
