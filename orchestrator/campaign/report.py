"""The campaign table (``campaign.csv``: a row per run and fault) and report (``report.md`` with figures)."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from zenfdi.orchestrator.analysis.margins import MarginPoint, margin_sweep
from zenfdi.orchestrator.results.summary import Summary, read_summary

if TYPE_CHECKING:
    from zenfdi.orchestrator.campaign.spec import CampaignSpec, Run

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


def recovery_columns(summary: Summary) -> dict[str, int]:
    """What the team's recovery cost and brought (docs/recovery.md), in runs that recover at all."""
    recovery = summary.recovery
    if recovery is None:
        return {}
    return {
        "recovery_requests": recovery.requests,
        "recovery_request_bytes": recovery.request_bytes,
        "recovery_replies": recovery.replies,
        "recovery_reply_bytes": recovery.reply_bytes,
        "recovery_in_time": recovery.in_time,
        "recovery_too_late": recovery.too_late,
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
            "max_age_s": summary.age_bound.max_age if summary.age_bound else None,
            "age_proven": summary.age_bound.proven if summary.age_bound else None,
            "false_alarms": len(summary.false_alarms),
            "false_alarms_premise_held": sum(a.premise_held is True for a in summary.false_alarms),
            "false_alarms_premise_not_held": sum(a.premise_held is False for a in summary.false_alarms),
            "outside_fraction": summary.guarantee.outside_fraction if summary.guarantee else None,
            "violation_fraction": summary.guarantee.violation_fraction if summary.guarantee else None,
            "expected_violation_fraction": summary.guarantee.expected_violation_fraction if summary.guarantee else None,
            "link_alarms": summary.link_alarm_count,
            "false_alarm_rate_per_robot_hour": summary.false_alarm_rate_per_robot_hour,
            "false_alarms_while_impaired": summary.false_alarms_while_impaired,
            "missed_tick_fraction": summary.timing.missed_tick_fraction if summary.timing else None,
            **link_columns(summary),
            **recovery_columns(summary),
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


AXIS_NAMES = {  # a swept field's name on a figure's axis, with its unit
    "network.default.delay": ("delay on every link", "s"),
    "network.default.loss": ("loss probability on every link", ""),
    "network.default.jitter.scale": ("jitter scale on every link", "s"),
    "network.default.duplicate": ("duplicate probability on every link", ""),
    "network.default.reorder": ("reorder probability on every link", ""),
    "thresholds.max_age": ("age bound max_age", "s"),
    "thresholds.clear_hold": ("alarm clear hold", "s"),
    "agents.rate": ("agent rate", "Hz"),
    "agents.k_o": ("observer gain k_o", ""),
    "agents.k_c": ("control gain k_c", ""),
    "plant.rate": ("plant rate", "Hz"),
    "plant.measurement_noise": ("measurement noise bound", "m"),
    "plant.model_uncertainty": ("model uncertainty bound", "m/s"),
    "robots.count": ("robots", ""),
    "duration": ("duration", "s"),
}
MARKERS = ("o", "s", "^", "D", "v", "P", "X")
LINESTYLES = ("-", "--", "-.", ":")


def axis_label(field: str) -> str:
    """``delay on every link [s]`` for ``network.default.delay``; other fields: their dotted path."""
    name, unit = AXIS_NAMES.get(field, (field, ""))
    return f"{name} [{unit}]" if unit else name


def value_label(field: str, value: Any) -> str:
    """``delay 0.05 s``: one series of a figure."""
    name, unit = AXIS_NAMES.get(field, (field.rsplit(".", 1)[-1], ""))
    short = name.replace(" on every link", "").replace(" probability", "")
    return f"{short} {value:g}{' ' + unit if unit else ''}" if isinstance(value, int | float) else f"{short} {value}"


def dodge(xs: Sequence[Any], index: int, count: int) -> list[Any]:
    """The x values of series ``index`` of ``count``, shifted by a little of the x range so that series
    with equal values stay apart (numbers only)."""
    if count <= 1 or not all(isinstance(x, int | float) for x in xs) or len(xs) < 2:
        return list(xs)
    span = max(xs) - min(xs) or 1.0
    return [x + (index - (count - 1) / 2) * 0.02 * span for x in xs]


def detection_figure(rows: Sequence[Row], x: str, series: str | None, mode: str, path: Path) -> None:
    """Detected-by-all rate and median delay against ``x``, one column per faulty robot; series that
    coincide are told apart by marker, line style and a small shift along x."""
    plt = _pyplot()
    robots = sorted({r["fault_robot"] for r in rows if r.get("fault_robot") is not None})
    kinds = {r["fault_robot"]: r["fault_kind"] for r in rows if r.get("fault_robot") is not None}
    columns = max(1, len(robots))
    fig, axes = plt.subplots(2, columns, figsize=(5 * columns, 6.5), squeeze=False)
    panels = (
        ("detected_by_all", rate, "share of runs detected by all observers"),
        ("delay_median_s", median, "median detection delay [s]"),
    )
    for col, robot in enumerate(robots):
        for row_index, (value, reducer, label) in enumerate(panels):
            ax = axes[row_index, col]
            groups = grouped(rows, x, series, robot, value, reducer)
            for n, (key, points) in enumerate(groups.items()):
                name = value_label(series, key) if series else None
                ax.plot(
                    dodge(list(points), n, len(groups)),
                    list(points.values()),
                    marker=MARKERS[n % len(MARKERS)],
                    ls=LINESTYLES[n % len(LINESTYLES)],
                    color=f"C{n}",
                    label=name,
                    alpha=0.85,
                )
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel(label)
            if value == "detected_by_all":
                ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"robot {robot} ({kinds[robot]} fault), {mode} thresholds", fontsize=9)
            if series:
                ax.legend(fontsize=8, framealpha=0.85)
    fig.suptitle(f"Detection against {axis_label(x)} (a fault never detected has no delay point)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def false_alarm_figure(rows: Sequence[Row], path: Path) -> None:
    """False alarms per robot-hour at each grid point (mean over seeds); with none at all, a figure
    that says so instead of an empty axis."""
    plt = _pyplot()
    per_point: dict[str, list[float]] = {}
    for (point, _seed), row in {(r["point"], r["seed"]): r for r in rows}.items():
        per_point.setdefault(point, []).append(row["false_alarm_rate_per_robot_hour"])
    runs = sum(len(v) for v in per_point.values())
    means = [float(np.mean(v)) for v in per_point.values()]
    if not any(means):
        fig, ax = plt.subplots(figsize=(8, 2.0))
        ax.set_xlim(0, 1)
        ax.set_xticks([0])
        ax.set_yticks([])
        ax.set_xlabel("false alarms per robot-hour")
        text = f"no false alarm in any of the {runs} runs ({len(per_point)} grid points)"
        ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    else:
        fig, ax = plt.subplots(figsize=(8, 1.4 + 0.24 * len(per_point)))
        ax.barh(range(len(per_point)), means, color="C3")
        ax.set_yticks(range(len(per_point)), list(per_point), fontsize=7)
        ax.invert_yaxis()  # the first grid point on top, as in the report's table
        ax.set_xlabel("false alarms per robot-hour")
    ax.set_title(f"False alarms at each grid point (mean over seeds, {runs} runs)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def margin_figure(sweeps: dict[str, list[MarginPoint]], path: Path) -> None:
    """Side by side: false alarms and detection against the margin μ is scaled by, one colour and
    marker per threshold variant (the same in both panels)."""
    plt = _pyplot()
    fig, (alarms, detection) = plt.subplots(1, 2, figsize=(10, 4.2))
    for index, (mode, points) in enumerate(sweeps.items()):
        margins = [p.margin for p in points]
        style = {"marker": MARKERS[index % len(MARKERS)], "ls": LINESTYLES[index % len(LINESTYLES)]}
        alarms.plot(
            margins, [p.false_alarm_rate_per_robot_hour for p in points], color=f"C{index}", label=mode, **style
        )
        detection.plot(margins, [p.detection_rate for p in points], color=f"C{index}", label=mode, **style)
    for ax in (alarms, detection):
        ax.axvline(1.0, color="k", lw=0.8, ls=":")
        ax.set_xlabel("threshold margin (μ multiplied by)")
    alarms.set_yscale("symlog", linthresh=1.0)
    alarms.set_ylim(bottom=0)
    alarms.set_ylabel("false alarms per robot-hour")
    alarms.set_title("false alarms (fewer with a larger margin)", fontsize=9)
    detection.set_ylim(-0.05, 1.05)
    detection.set_ylabel("share of faults detected by all observers")
    detection.set_title("detection (lost with a larger margin)", fontsize=9)
    detection.legend(fontsize=8, framealpha=0.85, loc="lower left")
    fig.suptitle("Margin sweep: the runs' traces replayed with μ scaled (dotted: the thresholds as run)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- report ---------------------------------------------------------------------------------------


def plotted_fields(spec: CampaignSpec) -> list[str]:
    """The swept fields figures and the inflation table can be drawn against: numbers only (the mode is
    a facet, not an axis; a sweep over whole sections, as configs/campaigns/loss-tolerant.yaml's links,
    is none)."""
    return [
        f
        for f in spec.sweep
        if f != "thresholds.mode" and all(isinstance(v, int | float) and not isinstance(v, bool) for v in spec.sweep[f])
    ]


def axis_pairs(fields: Sequence[str]) -> list[tuple[str, str | None]]:
    """Each swept field against the first other one as series (at most two fields plotted)."""
    if not fields:
        return []
    if len(fields) == 1:
        return [(fields[0], None)]
    return [(fields[0], fields[1]), (fields[1], fields[0])]


def facet_field(spec: CampaignSpec) -> str:
    """What the report's figures and tables are split by: the variants, else the threshold mode."""
    return "variant" if spec.variants else "threshold"


def facet_of(spec: CampaignSpec, run: Run) -> str:
    return str(run.params["variant"]) if spec.variants else run.scenario.thresholds.mode


def render_figures(
    spec: CampaignSpec,
    rows: Sequence[Row],
    figures: Path,
    sweeps: dict[str, list[MarginPoint]],
    inflation: dict[str, dict[Any, tuple[float, float, float]]],
) -> list[str]:
    figures.mkdir(exist_ok=True)
    fields = plotted_fields(spec)
    facet = facet_field(spec)
    facets = sorted({r[facet] for r in rows})
    images = []
    for value in facets:
        for x, series in axis_pairs(fields):
            name = f"detection-vs-{x.rsplit('.', 1)[-1]}" + (f"-{value}" if len(facets) > 1 else "") + ".png"
            detection_figure([r for r in rows if r[facet] == value], x, series, value, figures / name)
            images.append(name)
    false_alarm_figure(rows, figures / "false-alarms.png")
    margin_figure(sweeps, figures / "margin-sweep.png")
    images += ["false-alarms.png", "margin-sweep.png"]
    if inflation:
        unproven = {(r[facet], r[fields[0]]) for r in rows if r.get("age_proven") is False}
        inflation_figure(inflation, fields[0], figures / "threshold-inflation.png", unproven)
        images.append("threshold-inflation.png")
    return images


def steady_thresholds(folder: Path, count: int) -> np.ndarray | None:
    """(observer, target) m: each observer's thresholds at the run's last tick, from its trace."""
    rows = []
    for i in range(1, count + 1):
        path = folder / "traces" / f"observer-{i}.npz"
        if not path.exists():
            return None
        with np.load(path) as trace:
            rows.append(trace["threshold"][-1])
    return np.stack(rows)


def threshold_inflation(
    spec: CampaignSpec, runs: Sequence[Run], folders: Sequence[Path]
) -> dict[str, dict[Any, tuple[float, float, float]]]:
    """facet -> first swept value -> (min, median, max) over observers and targets of the run's last
    thresholds divided by those at the facet's first value (the other axes at their first values, seed
    the first one): how much a threshold grows with what is swept (e.g. mu(tau)/mu(0) against delay)."""
    fields = plotted_fields(spec)
    if not fields:
        return {}
    first = {f: spec.sweep[f][0] for f in spec.sweep if f not in (fields[0], "thresholds.mode")}
    chosen: dict[str, dict[Any, np.ndarray]] = {}
    for run, folder in zip(runs, folders, strict=True):
        if run.seed != spec.seeds[0] or any(run.params.get(f) != v for f, v in first.items()):
            continue
        values = steady_thresholds(folder, run.scenario.robots.count)
        if values is not None:
            chosen.setdefault(facet_of(spec, run), {})[run.params[fields[0]]] = values
    out: dict[str, dict[Any, tuple[float, float, float]]] = {}
    for facet, by_x in chosen.items():
        base = by_x.get(spec.sweep[fields[0]][0])
        if base is None:
            continue
        out[facet] = {}
        for x, values in sorted(by_x.items()):
            ratio = values / base
            out[facet][x] = (float(ratio.min()), float(np.median(ratio)), float(ratio.max()))
    return out


def inflation_figure(
    inflation: dict[str, dict[Any, tuple[float, float, float]]],
    x: str,
    path: Path,
    unproven: set[tuple[str, Any]] | frozenset[tuple[str, Any]] = frozenset(),
) -> None:
    """The steady thresholds' growth against the first swept field, per variant; a point whose runs'
    thresholds are not proven (an age bound that fell back to instant communication) is circled."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.8, 4.4))
    marked = False
    for index, (facet, points) in enumerate(sorted(inflation.items())):
        xs = list(points)
        low, mid, high = (np.array([points[v][n] for v in xs]) for n in range(3))
        style = {"marker": MARKERS[index % len(MARKERS)], "ls": LINESTYLES[index % len(LINESTYLES)]}
        ax.plot(xs, mid, color=f"C{index}", label=f"{facet} (median; band: min-max)", **style)
        ax.fill_between(xs, low, high, color=f"C{index}", alpha=0.15)
        for v, m in zip(xs, mid, strict=True):
            if (facet, v) in unproven:
                ax.plot(v, m, "o", ms=15, mfc="none", mec="k", mew=1.2, label=None if marked else "not proven")
                ax.annotate(
                    "not proven: the age bound\nfell back to instant communication",
                    (v, m),
                    xytext=(-12, 28),
                    textcoords="offset points",
                    ha="right",
                    fontsize=7,
                    arrowprops={"arrowstyle": "-", "lw": 0.6},
                )
                marked = True
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel("steady threshold / the same at the first value")
    ax.set_yscale("log")
    ax.legend(fontsize=8, framealpha=0.85)
    ax.set_title(f"How the thresholds grow with {axis_label(x)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def point_table(rows: Sequence[Row]) -> list[str]:
    robots = sorted({r["fault_robot"] for r in rows if r.get("fault_robot") is not None})
    # in real time a loaded machine makes agents miss ticks, which the rows then measure: say how many
    real_time = any(r.get("runner") == "emulator" for r in rows)
    lines = [
        "| point | "
        + " | ".join(f"robot {r} detected by all | robot {r} median delay s" for r in robots)
        + " | false alarms (premise held) | link alarms | proven | measured loss | measured delay p50 ms "
        "| y age p99 ms |" + (" missed ticks (worst seed) |" if real_time else ""),
        "|---|" + "---|---|" * len(robots) + "---|---|---|---|---|---|" + ("---|" if real_time else ""),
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
        false = sum(r["false_alarms"] for r in unique)
        held = sum(r.get("false_alarms_premise_held") or 0 for r in unique)
        proven = rate([r.get("age_proven") for r in unique])
        links = sum(r.get("link_alarms") or 0 for r in unique)
        measured = (
            f"{mean_of(unique, 'measured_loss'):.3f} | {mean_of(unique, 'measured_delay_p50_s', 1e3):.1f} | "
            f"{mean_of(unique, 'y_age_p99_s', 1e3):.1f}"
        )
        if real_time:
            missed = [float(r["missed_tick_fraction"]) for r in unique if r.get("missed_tick_fraction") is not None]
            measured += f" | {max(missed):.2%}" if missed else " | "
        lines.append(
            f"| {point} | " + " | ".join(cells) + f" | {false} ({held}) | {links} | {proven:.0%} | {measured} |"
        )
    return lines


def inflation_table(inflation: dict[str, dict[Any, tuple[float, float, float]]], x: str) -> list[str]:
    values = sorted({v for points in inflation.values() for v in points})
    lines = [
        f"Steady thresholds (last tick) over those at the first `{x}`, min–max over observers and targets"
        " (first seed; the other axes at their first values).",
        "",
        "| variant | " + " | ".join(f"{v}" for v in values) + " |",
        "|---|" + "---|" * len(values),
    ]
    for facet, points in sorted(inflation.items()):
        cells = [f"{points[v][0]:.2f}–{points[v][2]:.2f}" if v in points else "-" for v in values]
        lines.append(f"| {facet} | " + " | ".join(cells) + " |")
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
    facets = sorted({facet_of(spec, r) for r in runs})
    sweeps = {}
    for facet in facets:
        mine = [(r, f) for r, f in zip(runs, folders, strict=True) if facet_of(spec, r) == facet]
        sweeps[facet] = margin_sweep([r.scenario for r, _ in mine], [f for _, f in mine], spec.margins)
    inflation = threshold_inflation(spec, runs, folders)
    images = render_figures(spec, rows, out / "figures", sweeps, inflation)
    finished = len({(r["point"], r["seed"]) for r in rows})
    lines = [
        f"# Campaign `{spec.name}`",
        "",
        f"Base scenario `{spec.base}`, runner **{runner}**, seeds {spec.seeds}, "
        f"{len(runs)} runs ({finished} with results).",
        "",
    ]
    if spec.variants:
        lines += ["Variants: " + "; ".join(f"**{k}** `{v}`" for k, v in spec.variants.items()), ""]
    if spec.sweep:
        lines += ["Sweep: " + "; ".join(f"`{k}` ∈ {v}" for k, v in spec.sweep.items()), ""]
    lines += ["## Per grid point (means over seeds)", "", *point_table(rows)]
    lines += [
        "",
        "False alarms: in all seeds of the point; in brackets those raised while the premise of the proof held for"
        " the whole team (a proven threshold promises none of those). Link alarms: communication alarms raised."
        " Proven: the share of runs whose thresholds are proven for their age bound.",
    ]
    if inflation:
        lines += ["", "## Threshold inflation", "", *inflation_table(inflation, plotted_fields(spec)[0])]
    lines += ["", "## Threshold margin against false alarms", "", *margin_table(sweeps)]
    lines += ["", "## Figures", ""] + [f"![{name}](figures/{name})" for name in images]
    lines += ["", "Per-run results: `runs/<point>/seed-<s>/`; every run and fault as a row: `campaign.csv`.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
