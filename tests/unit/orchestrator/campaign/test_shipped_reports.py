"""The campaign reports shipped in docs/campaigns/ are what their campaign files give today.

- Every shipped report's ``campaign.yaml`` (the campaign as it was run) is its campaign file in
  configs/campaigns/ (same runner, seeds, sweeps, variants, fixed overrides, margins).
- For the lockstep reports, which are deterministic, a few runs are made again with today's code and
  their rows compared with the shipped ``campaign.csv``.

A report known to be out of date is listed in :data:`STALE_SPEC` or :data:`STALE_ROWS` with why: its
test is then expected to fail (strict), so that regenerating the report without removing it from the
list fails too. Regenerate one with the command in its campaign file, then copy ``report.md``,
``campaign.csv``, ``campaign.yaml`` and ``figures/`` into its docs folder.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import yaml

from tests.conftest import ROOT
from zenfdi.orchestrator.campaign.report import table_rows
from zenfdi.orchestrator.campaign.spec import load_campaign
from zenfdi.orchestrator.lockstep.runner import simulate

CONFIGS = ROOT / "configs" / "campaigns"
SHIPPED = sorted((ROOT / "docs" / "campaigns").rglob("campaign.yaml"))
SPEC_FIELDS = ("name", "base", "runner", "seeds", "sweep", "variants", "set", "margins")
COMPARED = ("detected_by_all", "observers_detecting", "delay_median_s", "delay_last_s", "false_alarms")
ROWS_CHECKED = 3  # runs made again per lockstep report: the first, middle and last grid point, first seed

STALE_SPEC: dict[str, str] = {  # the campaign file changed since the report was made
}
STALE_ROWS: dict[str, str] = {  # today's code gives other rows
}
# Emulator reports cannot be remade here (real time, not deterministic); their rows are not checked.
# delay-loss, an emulator campaign, ships a lockstep report (its report says so), whose rows are.


def shipped_name(path: Path) -> str:
    return str(yaml.safe_load(path.read_text())["name"])


def config_of(name: str) -> Path:
    return CONFIGS / f"{name}.yaml"


def expect(stale: dict[str, str], name: str) -> list[pytest.MarkDecorator]:
    return [pytest.mark.xfail(strict=True, reason=f"{name}: {stale[name]}")] if name in stale else []


@pytest.mark.parametrize(
    "shipped",
    [pytest.param(p, id=shipped_name(p), marks=expect(STALE_SPEC, shipped_name(p))) for p in SHIPPED],
)
def test_a_shipped_report_was_made_by_its_campaign_file_as_it_is(shipped):
    ran = yaml.safe_load(shipped.read_text())
    config = config_of(ran["name"])
    assert config.is_file(), f"{shipped}: no campaign file {config} for it"
    now = yaml.safe_load(config.read_text())
    for field in SPEC_FIELDS:
        if field == "runner":
            continue  # a campaign may be run with --runner; the report says which
        default: object = {} if field in ("sweep", "variants", "set") else None
        assert ran.get(field, default) == now.get(field, default), (
            f"{shipped.parent}: {field} is {ran.get(field)!r} there but {now.get(field)!r} in {config}; "
            "regenerate the report"
        )


LOCKSTEP = [p for p in SHIPPED if yaml.safe_load(p.read_text())["runner"] == "lockstep"]


def same(shipped: str, now: object) -> bool:
    if shipped in ("", "None") or now is None:
        return shipped in ("", "None") and now is None
    if isinstance(now, bool) or shipped in ("True", "False"):
        return str(now) == shipped
    return math.isclose(float(shipped), float(now), rel_tol=1e-6, abs_tol=1e-9)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "shipped",
    [pytest.param(p, id=shipped_name(p), marks=expect(STALE_ROWS, shipped_name(p))) for p in LOCKSTEP],
)
def test_a_shipped_lockstep_report_has_the_rows_todays_code_gives(shipped, tmp_path):
    name = shipped_name(shipped)
    spec, runs = load_campaign(config_of(name), "lockstep")
    first = [r for r in runs if r.seed == spec.seeds[0]]
    points = sorted({0, len(first) // 2, len(first) - 1})[:ROWS_CHECKED]
    with (shipped.parent / "campaign.csv").open() as handle:
        table = list(csv.DictReader(handle))
    for index in points:
        run = first[index]
        folder = tmp_path / run.name
        simulate(run.scenario, folder, figures=False)
        for row in table_rows([run], [folder]):
            match = [
                r
                for r in table
                if r["point"] == run.name
                and r["seed"] == str(run.seed)
                and r.get("fault_robot") == str(row.get("fault_robot"))
                and r.get("fault_start") == str(row.get("fault_start"))  # a robot may have two faults
            ]
            assert len(match) == 1, f"{name}: no row {run.name} seed {run.seed} robot {row.get('fault_robot')}"
            for column in COMPARED:
                if column in match[0]:
                    assert same(match[0][column], row.get(column)), (
                        f"{name} {run.name} seed {run.seed} robot {row.get('fault_robot')}: {column} is "
                        f"{match[0][column]} in the shipped report but {row.get(column)} today; regenerate it"
                    )
