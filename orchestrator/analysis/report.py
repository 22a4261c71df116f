"""The campaign table (``campaign.csv``: a row per run and fault) and report (``report.md`` with figures)."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from zenfdi.orchestrator.analysis.margins import MarginPoint, margin_sweep
from zenfdi.orchestrator.results import Summary, read_summary

if TYPE_CHECKING:
    from zenfdi.orchestrator.campaign import CampaignSpec, Run

Row = dict[str, Any]


# --- table ----------------------------------------------------------------------------------------


def link_columns(summary: Summary) -> dict[str, float | None]:
    """Measured loss (mean over links), delay p50 (median over links) and y age p99 (worst link)."""
    links = list(summary.network.links.values())
    loss = [link.measured_loss for link in links if link.measured_loss is not None]
    delay = [link.delay_s.p50 for link in links if link.delay_s and link.delay_s.p50 is not None]
    age = [link.age_s.p99 for link in links if link.age_s and link.age_s.p99 is not None]
    return {
        "measured_loss": statistics.mean(loss) if loss else None,
        "measured_delay_p50_s": statistics.median(delay) if delay else None,
        "y_age_p99_s": max(age) if age else None,
    }


def table_rows(runs: Sequence[Run], folders: Sequence[Path]) -> list[Row]:
    rows = []
    for run, folder in zip(runs, folders, strict=True):
        path = folder / "summary.json"
        if not path.exists():
            continue
        summary = read_summary(path)
        common: Row = {
            "point": run.name,
            **run.params,
            "seed": run.seed,
            "runner": summary.runner,
            "threshold": summary.threshold,
            "false_alarms": len(summary.false_alarms),
            "false_alarm_rate_per_robot_hour": summary.false_alarm_rate_per_robot_hour,
            "false_alarms_while_impaired": summary.false_alarms_while_impaired,
            "missed_tick_fraction": summary.timing.missed_tick_fraction if summary.timing else None,
            **link_columns(summary),
        }
        if not summary.faults:
            rows.append(common)
        for fault in summary.faults:
            rows.append(
                {
                    **common,
                    "fault_robot": fault.robot,
                    "fault_kind": fault.kind,
                    "fault_start": fault.start,
                    "detected_by_any": fault.detected_by_any,
                    "detected_by_all": fault.detected_by_all,
                    "observers_detecting": sum(t is not None for t in fault.detected_by.values()),
                    "isolation_correct": fault.isolation_correct,
                    "delay_first_s": fault.delay.first,
                    "delay_median_s": fault.delay.median,
                    "delay_last_s": fault.delay.last,
                    "time_to_clear_median_s": fault.time_to_clear.median if fault.time_to_clear else None,
                }
            )
    return rows


def write_csv(rows: Sequence[Row], path: Path) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


# --- reductions -----------------------------------------------------------------------------------


def rate(values: Sequence[Any]) -> float:
    return float(np.mean([bool(v) for v in values])) if values else float("nan")


def median(values: Sequence[Any]) -> float:
    return float(np.median(values)) if values else float("nan")


def mean_of(rows: Sequence[Row], key: str, scale: float = 1.0) -> float:
    values = [r[key] * scale for r in rows if r.get(key) is not None]
    return float(np.mean(values)) if values else float("nan")


def grouped(
    rows: Sequence[Row], x: str, series: str | None, robot: int, value: str, reducer: Callable[[list[Any]], float]
) -> dict[Any, dict[Any, float]]:
    """series value -> x value -> reducer(values of ``value``) over the rows of fault robot ``robot``."""
    groups: dict[Any, dict[Any, list[Any]]] = {}
    for row in rows:
        if row.get("fault_robot") != robot:
            continue
        key = row.get(series) if series else "all"
        groups.setdefault(key, {}).setdefault(row[x], []).append(row.get(value))
    return {
        k: {xv: reducer([v for v in vs if v is not None]) for xv, vs in sorted(g.items())} for k, g in groups.items()
    }


# --- figures --------------------------------------------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def detection_figure(rows: Sequence[Row], x: str, series: str | None, mode: str, path: Path) -> None:
    """Detected-by-all rate and median delay against ``x``, one column per faulty robot."""
    plt = _pyplot()
    robots = sorted({r["fault_robot"] for r in rows if r.get("fault_robot") is not None})
    kinds = {r["fault_robot"]: r["fault_kind"] for r in rows if r.get("fault_robot") is not None}
    columns = max(1, len(robots))
    fig, axes = plt.subplots(2, columns, figsize=(5 * columns, 6.5), squeeze=False)
    panels = (
        ("detected_by_all", rate, "detected by all observers"),
        ("delay_median_s", median, "median detection delay [s]"),
    )
    for col, robot in enumerate(robots):
        for row_index, (value, reducer, label) in enumerate(panels):
            ax = axes[row_index, col]
            for key, points in grouped(rows, x, series, robot, value, reducer).items():
                name = f"{series.rsplit('.', 1)[-1]}={key}" if series else None
                ax.plot(list(points), list(points.values()), "o-", label=name)
            ax.set_xlabel(x)
            ax.set_ylabel(label)
            ax.set_title(f"robot {robot} ({kinds[robot]}), {mode} thresholds", fontsize=9)
            if series:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def false_alarm_figure(rows: Sequence[Row], path: Path) -> None:
    plt = _pyplot()
    per_point: dict[str, list[float]] = {}
    for (point, _seed), row in {(r["point"], r["seed"]): r for r in rows}.items():
        per_point.setdefault(point, []).append(row["false_alarm_rate_per_robot_hour"])
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.bar(range(len(per_point)), [np.mean(v) for v in per_point.values()])
    ax.set_xticks(range(len(per_point)), list(per_point), rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("false alarms per robot-hour")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def margin_figure(sweeps: dict[str, list[MarginPoint]], path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    twin = ax.twinx()
    for index, (mode, points) in enumerate(sweeps.items()):
        margins = [p.margin for p in points]
        ax.plot(
            margins,
            [p.false_alarm_rate_per_robot_hour for p in points],
            "o-",
            color=f"C{3 + index}",
            label=f"{mode}: false alarms / robot-hour",
        )
        twin.plot(
            margins, [p.detection_rate for p in points], "s--", color=f"C{index}", label=f"{mode}: detected by all"
        )
    ax.set_xlabel("threshold margin (multiplier of mu)")
    ax.set_ylabel("false alarms per robot-hour (o, solid)")
    ax.set_yscale("symlog", linthresh=1.0)
    twin.set_ylabel("faults detected by all observers (s, dashed)")
    twin.set_ylim(0, 1.05)
    fig.tight_layout()
    fig.legend(fontsize=7, loc="lower center", ncol=2)
    fig.subplots_adjust(bottom=0.38)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- report ---------------------------------------------------------------------------------------


def axis_pairs(fields: Sequence[str]) -> list[tuple[str, str | None]]:
    """Each swept field against the first other one as series (at most two fields plotted)."""
    if not fields:
        return []
    if len(fields) == 1:
        return [(fields[0], None)]
    return [(fields[0], fields[1]), (fields[1], fields[0])]


def render_figures(
    spec: CampaignSpec, rows: Sequence[Row], figures: Path, sweeps: dict[str, list[MarginPoint]]
) -> list[str]:
    figures.mkdir(exist_ok=True)
    fields = [f for f in spec.sweep if f != "thresholds.mode"]  # the mode is a facet, not an axis
    modes = sorted({r["threshold"] for r in rows})
    images = []
    for mode in modes:
        for x, series in axis_pairs(fields):
            name = f"detection-vs-{x.rsplit('.', 1)[-1]}" + (f"-{mode}" if len(modes) > 1 else "") + ".png"
            detection_figure([r for r in rows if r["threshold"] == mode], x, series, mode, figures / name)
            images.append(name)
    false_alarm_figure(rows, figures / "false-alarms.png")
    margin_figure(sweeps, figures / "margin-sweep.png")
    return [*images, "false-alarms.png", "margin-sweep.png"]


def point_table(rows: Sequence[Row]) -> list[str]:
    robots = sorted({r["fault_robot"] for r in rows if r.get("fault_robot") is not None})
    lines = [
        "| point | "
        + " | ".join(f"robot {r} detected by all | robot {r} median delay s" for r in robots)
        + " | false alarms / robot-hour | measured loss | measured delay p50 ms | y age p99 ms |",
        "|---|" + "---|---|" * len(robots) + "---|---|---|---|",
    ]
    per_point: dict[str, list[Row]] = {}
    for row in rows:
        per_point.setdefault(row["point"], []).append(row)
    for point, point_rows in per_point.items():
        cells = []
        for robot in robots:
            mine = [r for r in point_rows if r.get("fault_robot") == robot]
            delays = [r["delay_median_s"] for r in mine if r["delay_median_s"] is not None]
            cells += [f"{rate([r['detected_by_all'] for r in mine]):.2f}", f"{median(delays):.2f}"]
        unique = list({r["seed"]: r for r in point_rows}.values())
        lines.append(
            f"| {point} | " + " | ".join(cells) + f" | {mean_of(unique, 'false_alarm_rate_per_robot_hour'):.1f} | "
            f"{mean_of(unique, 'measured_loss'):.3f} | {mean_of(unique, 'measured_delay_p50_s', 1e3):.1f} | "
            f"{mean_of(unique, 'y_age_p99_s', 1e3):.1f} |"
        )
    return lines


def margin_table(sweeps: dict[str, list[MarginPoint]]) -> list[str]:
    lines = [
        "The runs' traces replayed with μ scaled by each margin through the same decision rule (30) "
        "and scoring (a margin below 1 gives up the rigorous guarantee of the `exact` mode).",
        "",
        "| thresholds | margin | false alarms / robot-hour | faults detected by all | median delay s |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {mode} | {p.margin} | {p.false_alarm_rate_per_robot_hour:.1f} | {p.detection_rate:.2f} "
        f"| {p.median_delay_s:.2f} |"
        for mode, points in sweeps.items()
        for p in points
    ]
    return lines


def report(
    spec: CampaignSpec, runs: Sequence[Run], folders: Sequence[Path], rows: Sequence[Row], out: Path, runner: str
) -> Path:
    """``out/report.md`` and its figures; ``folders[i]`` holds the results of ``runs[i]``."""
    modes = sorted({r["threshold"] for r in rows})
    sweeps = {}
    for mode in modes:
        mine = [(r, f) for r, f in zip(runs, folders, strict=True) if r.scenario.thresholds.mode == mode]
        sweeps[mode] = margin_sweep([r.scenario for r, _ in mine], [f for _, f in mine], spec.margins)
    images = render_figures(spec, rows, out / "figures", sweeps)
    finished = len({(r["point"], r["seed"]) for r in rows})
    lines = [
        f"# Campaign `{spec.name}`",
        "",
        f"Base scenario `{spec.base}`, runner **{runner}**, seeds {spec.seeds}, "
        f"{len(runs)} runs ({finished} with results).",
        "",
    ]
    if spec.sweep:
        lines += ["Sweep: " + "; ".join(f"`{k}` ∈ {v}" for k, v in spec.sweep.items()), ""]
    lines += ["## Per grid point (means over seeds)", "", *point_table(rows)]
    lines += ["", "## Threshold margin against false alarms", "", *margin_table(sweeps)]
    lines += ["", "## Figures", ""] + [f"![{name}](figures/{name})" for name in images]
    lines += ["", "Per-run results: `runs/<point>/seed-<s>/`; every run and fault as a row: `campaign.csv`.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
