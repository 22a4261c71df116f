"""The report of the loss-tolerant campaign (configs/campaigns/loss-tolerant.yaml): per grid point, the
fraction of ticks outside the guarantee (measured and expected from the loss model), false alarms with
the premise of the proof held and not held, detection delays per fault and observer, and the goal
point's verdict. Reads results, runs nothing; points without results are listed as pending.

    python -m zenfdi.orchestrator.analysis.guarantee_report RESULTS OUT [--campaign FILE] [--wall S]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.results.summary import Summary, read_summary
from zenfdi.scenario import LinkSettings
from zenfdi.scenario.io import read_yaml

CAMPAIGN = Path(__file__).resolve().parents[2] / "configs" / "campaigns" / "loss-tolerant.yaml"
GOAL_INSIDE = 0.999  # of ticks inside the guarantee


@dataclass
class Point:
    """One grid point of the campaign and the summaries of its seeds found."""

    index: int
    variant: str
    network: dict[str, Any]
    summaries: list[Summary] = field(default_factory=list)

    @property
    def settings(self) -> LinkSettings:
        return LinkSettings.model_validate(self.network)

    @property
    def base_lag(self) -> float:
        link = self.settings
        extra = link.delay + link.jitter.scale + (link.reorder_delay if link.reorder else 0.0)
        return round(extra + 0.02, 3)

    @property
    def jitter(self) -> str:
        link = self.settings
        kind = link.jitter.kind if link.jitter.scale else "none"
        return kind + (f", reorder {link.reorder:.0%}" if link.reorder else "")

    @property
    def loss(self) -> str:
        if self.network.get("burst"):
            return "Gilbert-Elliott"
        return f"{self.network.get('loss', 0.0):.0%}"


def link_key(settings: dict[str, Any]) -> str:
    """One link's settings, every default filled in, as a comparable string."""
    return json.dumps(LinkSettings.model_validate(settings).model_dump(mode="json"), sort_keys=True)


def points(campaign: dict[str, Any], results: Path) -> list[Point]:
    """Every point of the grid (variants x the one sweep), in the campaign's order, with the summaries of
    its seeds: a run folder belongs to the point of its variant (in its name) and its link settings (in
    its scenario.yaml), so results of a campaign file with fewer variants or points count too."""
    variants = list(campaign.get("variants", {}))
    (values,) = campaign["sweep"].values()
    grid = [
        Point(v * len(values) + s, name, dict(net)) for v, name in enumerate(variants) for s, net in enumerate(values)
    ]
    by_key = {(p.variant, link_key(p.network)): p for p in grid}
    for seed in sorted((results / "runs").glob("p*/seed-*")):
        name = seed.parent.name
        if "variant=" not in name or not (seed / "summary.json").exists():
            continue
        variant = name.split("variant=", 1)[1].split("_", 1)[0]
        link = read_yaml(seed / "scenario.yaml").get("network", {}).get("default", {})
        point = by_key.get((variant, link_key(link)))
        if point is not None:
            point.summaries.append(read_summary(seed / "summary.json"))
    return grid


def mean(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def percent(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{100 * value:.{digits}f}"


def delays(summaries: Sequence[Summary], robot: int, observers: int) -> str:
    """Median over seeds of each observer's detection delay of the fault of ``robot`` (s); '-' where an
    observer missed it in some seed (with how many seeds)."""
    cells = []
    for observer in range(1, observers + 1):
        found, missed = [], 0
        for summary in summaries:
            for fault in summary.faults:
                if fault.robot != robot:
                    continue
                t = fault.detected_by.get(str(observer))
                if t is None:
                    missed += 1
                else:
                    found.append(t - fault.start)
        cell = f"{statistics.median(found):.1f}" if found else "–"
        cells.append(cell + (f" ({missed}✗)" if missed else ""))
    return " / ".join(cells)


def row(point: Point) -> str:
    s = point.summaries
    head = f"| {point.index} | {point.base_lag:g} | {point.jitter} | {point.loss} | {point.variant} |"
    if not s:
        return head + " pending | " + " | ".join([""] * 8) + " |"
    proven = sum(bool(x.age_bound and x.age_bound.proven) for x in s)
    window = {round(x.guarantee.window_s / 0.02) for x in s if x.guarantee}
    guarantee = [x.guarantee for x in s]
    outside = mean([g.outside_fraction if g else None for g in guarantee])
    beyond = mean([g.violation_fraction if g else None for g in guarantee])
    expected = mean([g.expected_violation_fraction if g else None for g in guarantee])
    held = sum(a.premise_held is True for x in s for a in x.false_alarms)
    not_held = sum(a.premise_held is False for x in s for a in x.false_alarms)
    unproven = sum(a.premise_held is None for x in s for a in x.false_alarms)
    count = s[0].robots
    k = "/".join(str(w) for w in sorted(window)) or "–"
    return (
        head + f" {len(s)} | {proven}/{len(s)} | {k} | {percent(outside)} | {percent(beyond)} | {percent(expected)} |"
        f" {held} / {not_held} / {unproven} | {delays(s, 3, count)} | {delays(s, 2, count)} |"
    )


def goal(grid: Sequence[Point]) -> list[str]:
    """The verdict at base lag 0.5 s, jitter, 30 % loss, per reception."""
    lines = []
    for point in grid:
        if not (point.base_lag == 0.5 and point.jitter == "uniform" and point.loss == "30%"):
            continue
        s = point.summaries
        if not s:
            lines.append(f"- **{point.variant}**: pending (no results yet).")
            continue
        misses = []
        proven = all(x.age_bound and x.age_bound.proven for x in s)
        if not proven:
            misses.append("not proven")
        inside = [1.0 - x.guarantee.outside_fraction for x in s if x.guarantee]
        worst = min(inside) if inside else None
        if worst is not None and worst < GOAL_INSIDE:
            misses.append(f"inside the guarantee in {100 * worst:.2f} % of ticks at worst (goal 99.9 %)")
        false = sum(len(x.false_alarms) for x in s)
        if false:
            misses.append(f"{false} false alarms")
        missed = sorted(
            {
                (f.robot, int(o))
                for x in s
                for f in x.faults
                for o, t in f.detected_by.items()
                if t is None and f.observed
            }
        )
        if missed:
            misses.append(
                f"{len(missed)} (fault, observer) pairs missed in some seed: "
                + ", ".join(f"robot {r} at observer {o}" for r, o in missed)
            )
        verdict = "meets the goal" if not misses else "misses: " + "; ".join(misses)
        lines.append(f"- **{point.variant}** ({len(s)} seeds): {verdict}.")
    return lines


def render(campaign_path: Path, results: Path, wall: float | None) -> str:
    campaign = read_yaml(campaign_path)
    grid = points(campaign, results)
    done = sum(len(p.summaries) for p in grid)
    seeds = len(campaign.get("seeds", [0]))
    pending = [p for p in grid if not p.summaries]
    lines = [
        f"# Campaign `{campaign['name']}`",
        "",
        f"`{campaign_path.name}`: runner **{campaign.get('runner', 'lockstep')}**, seeds {campaign.get('seeds')}, "
        f"{len(grid)} points × {seeds} seeds = {len(grid) * seeds} runs; {done} with results"
        + (f", {len(pending)} points pending ({', '.join(sorted({p.variant for p in pending}))})" if pending else "")
        + "."
        + (f" Wall time of the runs with results: {wall / 60:.1f} min." if wall else ""),
        "",
        "## Goal: base lag 0.5 s, jitter, 30 % loss",
        "",
        "A proven threshold that stays proven in ≥ 99.9 % of ticks, raises no false alarm, and flags both paper "
        "faults at every observer:",
        "",
        *goal(grid),
        "",
        "## Per grid point",
        "",
        "Outside: % of ticks at which the premise of the proof did not hold for the whole team (with the 5 % "
        're-entry margin, docs/math.md "a guarantee that comes back"), mean over seeds. Beyond: % of ticks at '
        "which some agent used a Y beyond the bound (base lag + window); expected: what the loss model makes "
        "expect of it. False alarms: with the premise held / not held / in runs where nothing is proven (all "
        "seeds). Delays: median over seeds of each observer's detection delay (s), observers 1 / 2 / 3 / 4 / 5; "
        "(n✗) = missed in n seeds. K: the lag window in agent periods.",
        "",
        "| # | base lag s | jitter | loss | reception | seeds | proven | K | outside % | beyond % | expected % "
        "| false alarms | robot 3 additive: delays | robot 2 stop: delays |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *(row(p) for p in grid),
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("results", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--campaign", type=Path, default=CAMPAIGN)
    parser.add_argument("--wall", type=float, default=None, help="s the campaign took, to state in the report")
    args = parser.parse_args(argv)
    try:
        text = render(args.campaign, args.results, args.wall)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "report.md").write_text(text)
    except (ZenfdiError, OSError, KeyError, ValueError) as exc:
        print(f"guarantee_report: {exc}", file=sys.stderr)
        return 2
    print(args.out / "report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
