"""The accommodation campaign's report (docs/campaigns/accommodation/): reads the runs of a campaign
folder, writes ``README.md`` (tables and the issue's goal, checked) and ``figures/*.png``; runs nothing.
Either runner's campaign: both write the same ``accommodation.json`` and ``.npz``
(:func:`analysis.accommodation.score_run`).

    python -m zenfdi.orchestrator.analysis.accommodation_report CAMPAIGN_DIR OUT_DIR
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.analysis.figures import plt, save
from zenfdi.scenario import load_scenario

MODES = ("none", "exclude", "compensate", "both")
GOAL_WINDOW = 10.0  # s after an isolation


def runs(campaign: Path) -> list[dict[str, Any]]:
    """Every finished run of the campaign folder: its grid point, seed, accommodation and summary."""
    out = []
    for folder in sorted((campaign / "runs").glob("*/seed-*")):
        score_path, summary_path = folder / "accommodation.json", folder / "summary.json"
        if not (score_path.exists() and summary_path.exists()):
            continue
        scenario = load_scenario(folder / "scenario.yaml")
        out.append(
            {
                "folder": folder,
                "variant": "second-fault" if len(scenario.faults) > 2 else "paper",
                "mode": scenario.accommodation.mode,
                "delay": scenario.network.default.delay,
                "loss": scenario.network.default.loss,
                "seed": scenario.seed,
                "runner": json.loads(summary_path.read_text())["runner"],
                "score": json.loads(score_path.read_text()),
                "summary": json.loads(summary_path.read_text()),
            }
        )
    if not out:
        raise ZenfdiError(f"{campaign}: expected finished runs under runs/*/seed-* but found none")
    return out


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.2f}" if values else "-"


def _max(values: list[float]) -> str:
    return f"{max(values):.2f}" if values else "-"


def table(rows: list[dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    groups: dict[tuple[str, str, float, float], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[(row["variant"], row["mode"], row["delay"], row["loss"])].append(row)
    lines = [
        "| faults | mode | delay s | loss | runs | excluded rightly | excluded wrongly | onset→exclusion s "
        "(median, robot 3 / 2) | onset→settled s (robot 3) | recovery s (max) | within 10 s (cut short) | false alarms "
        "after switch | final formation error m (median) | 2nd fault detected |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    goal = {
        "both_exclusions": 0,
        "both_recovered": 0,
        "both_cut": 0,
        "wrong": 0,
        "second_runs": 0,
        "second_detected": 0,
    }
    order = sorted(groups, key=lambda k: (k[0] != "paper", MODES.index(k[1]), k[2], k[3]))
    for key in order:
        group = groups[key]
        variant, mode, delay, loss = key
        right = sum(sum(1 for e in r["score"]["excluded"] if e["rightly"]) for r in group)
        wrong = sum(len(r["score"]["excluded_wrongly"]) for r in group)
        to_excl: dict[int, list[float]] = {3: [], 2: []}
        recoveries, within, total, cut = [], 0, 0, 0
        for r in group:
            for e in r["score"]["excluded"]:
                if e["robot"] in to_excl and e["onset_to_exclusion"] is not None:
                    to_excl[e["robot"]].append(e["onset_to_exclusion"])
                total += 1
                if e["recovery"] is not None:
                    recoveries.append(e["recovery"])
                    within += e["recovery"] <= GOAL_WINDOW
                else:
                    cut += cut_short(e)
        settled = [
            c["onset_to_settled"]
            for r in group
            for c in r["score"]["compensated"]
            if c.get("onset_to_settled") is not None and c["robot"] == 3
        ]
        false_after = sum(len(r["score"]["false_alarms_after_switch"]) for r in group)
        final = [r["score"]["final_formation_error"] for r in group if r["score"]["final_formation_error"] is not None]
        second = "-"
        if variant == "second-fault":
            detected = sum(1 for r in group if r["summary"]["faults"][2]["detected_by_any"])
            second = f"{detected}/{len(group)}"
            if mode == "both":
                goal["second_runs"] += len(group)
                goal["second_detected"] += detected
        if mode == "both":
            goal["both_exclusions"] += total
            goal["both_recovered"] += within
            goal["both_cut"] += cut
        goal["wrong"] += wrong
        lines.append(
            f"| {variant} | {mode} | {delay:g} | {loss:g} | {len(group)} | {right} | {wrong} | "
            f"{_median(to_excl[3])} / {_median(to_excl[2])} | {_median(settled)} | {_max(recoveries)} | "
            f"{within}/{total}{f' ({cut})' if cut else ''} | {false_after} | {_median(final)} | {second} |"
        )
    return lines, goal


def cut_short(exclusion: dict[str, Any]) -> bool:
    """An exclusion not seen recovering because less than GOAL_WINDOW s of run (before the next onset or
    the end) followed it: its recovery could not be seen, which is not a recovery that failed."""
    window = exclusion.get("window")
    return exclusion["recovery"] is None and window is not None and window < GOAL_WINDOW


def agreement(rows: list[dict[str, Any]]) -> tuple[int, int]:
    """Exclusions decided at one tick by every robot still in the team (the excluded one aside), of all."""
    same = total = 0
    for row in rows:
        gone: set[int] = set()
        for entry in row["score"]["excluded"]:
            robot = entry["robot"]
            times = {
                e["t"]
                for e in row["score"]["events"]
                if e["kind"] == "exclude" and e["robot"] == robot and e["observer"] != robot
            }
            deciders = {e["observer"] for e in row["score"]["events"] if e["kind"] == "exclude" and e["robot"] == robot}
            team = set(range(1, int(row["summary"]["robots"]) + 1)) - gone - {robot}
            total += 1
            same += len(times) == 1 and team <= deciders
            gone.add(robot)
    return same, total


def error_figure(rows: list[dict[str, Any]], out: Path, variant: str) -> Path | None:
    chosen = {
        r["mode"]: r for r in rows if r["variant"] == variant and r["seed"] == 0 and r["delay"] == 0 and r["loss"] == 0
    }
    if not chosen:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for mode in MODES:
        if mode not in chosen:
            continue
        with np.load(chosen[mode]["folder"] / "accommodation.npz") as data:
            axes[0].plot(data["t"], data["centroid"], label=mode, lw=1)
            axes[1].plot(data["t"], data["formation"], label=mode, lw=1)
    level = chosen[next(iter(chosen))]["score"]["fault_free_level"]
    if level:
        axes[1].axhline(2 * level, color="k", ls=":", lw=0.8, label="2 x fault-free level")
    for ax, name in zip(axes, ("centroid error (m)", "formation error (m)"), strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("t (s)")
    axes[0].legend(ncol=4, fontsize=8)
    axes[0].set_title(f"{variant} faults, seed 0, no delay or loss: the errors of the team that remains")
    return save(fig, out / f"errors-{variant}.png")


def paths_figure(rows: list[dict[str, Any]], out: Path, variant: str) -> Path | None:
    chosen = {
        r["mode"]: r for r in rows if r["variant"] == variant and r["seed"] == 0 and r["delay"] == 0 and r["loss"] == 0
    }
    if "both" not in chosen or "none" not in chosen:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for ax, mode in zip(axes, ("none", "both"), strict=True):
        with np.load(chosen[mode]["folder"] / "accommodation.npz") as data:
            t, points = data["t"], data["points"]
        switch = chosen["both"]["score"]["first_switch"]  # the same cut for both panels
        cut = np.searchsorted(t, switch) if switch else len(t)
        for robot in range(points.shape[1]):
            line = ax.plot(points[:cut, robot, 0], points[:cut, robot, 1], lw=0.8, alpha=0.6)[0]
            ax.plot(
                points[cut:, robot, 0],
                points[cut:, robot, 1],
                lw=1.6,
                color=line.get_color(),
                label=f"robot {robot + 1}",
            )
            ax.plot(*points[-1, robot], "o", color=line.get_color())
        ax.set_title(f"{mode}: thin before the first switch ({switch:.1f} s), thick after" if switch else mode)
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].set_ylabel("y (m)")
    axes[1].legend(fontsize=8)
    return save(fig, out / f"paths-{variant}.png")


def write_report(campaign: Path, out: Path) -> Path:
    rows = runs(campaign)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    lines, goal = table(rows)
    same, total = agreement(rows)
    figures = [
        f
        for variant in ("paper", "second-fault")
        for f in (error_figure(rows, out / "figures", variant), paths_figure(rows, out / "figures", variant))
        if f is not None
    ]
    runners = sorted({r["runner"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    second = [r for r in rows if r["variant"] == "second-fault"]
    goal_lines = [
        f"- with `both`, exclusions whose remaining team's formation error returned within 2 x its fault-free level "
        f"within {GOAL_WINDOW:g} s: {goal['both_recovered']}/{goal['both_exclusions']}"
        + (
            f" ({goal['both_cut']} followed by less than {GOAL_WINDOW:g} s of run, so not seen either way)"
            if goal["both_cut"]
            else ""
        )
        + ";",
        f"- healthy robots excluded, every mode and run: {goal['wrong']};",
    ]
    if second:
        goal_lines.append(
            f"- the second fault (robot 3 at 50 s, after its first was compensated) detected with `both`: "
            f"{goal['second_detected']}/{goal['second_runs']} runs (with `exclude` robot 3 is out of the team by "
            "then: nobody watches it any more, by design, so its second fault is not flagged);"
        )
    goal_lines.append(f"- exclusions decided at one tick by every robot still in the team: {same}/{total}.")
    text = [
        f"# Accommodation campaign ({campaign.name})",
        "",
        f"{len(rows)} {'/'.join(runners)} runs read from `{campaign.name}` by "
        "`python -m zenfdi.orchestrator.analysis.accommodation_report`",
        '(docs/accommodation.md says what each column is; "cut short": exclusions followed by less than '
        f"{GOAL_WINDOW:g} s of run, whose recovery could not be seen).",
        "",
        "## The issue's goal, checked",
        "",
        *goal_lines,
        "",
        f"## Every grid point (seeds {', '.join(map(str, seeds))})",
        "",
        *lines,
        "",
        "## Figures",
        "",
        *[f"![{f.stem}](figures/{f.name})" for f in figures],
        "",
    ]
    path = out / "README.md"
    path.write_text("\n".join(text))
    return path


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(
            "usage: python -m zenfdi.orchestrator.analysis.accommodation_report CAMPAIGN_DIR OUT_DIR", file=sys.stderr
        )
        return 2
    try:
        print(write_report(Path(argv[0]), Path(argv[1])))
    except ZenfdiError as exc:
        print(f"accommodation_report: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
