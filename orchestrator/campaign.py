"""Fault and network campaigns (``zenfdi campaign``): a base scenario, a grid of sweeps x seeds.

Every grid point and seed is validated before the first run starts. Each run goes to
``DIR/runs/<point>/seed-<s>`` through a temporary folder renamed when the run has finished, so a
killed campaign loses nothing finished and a rerun skips what is done. Then ``DIR/campaign.csv``
(one row per run and fault) and ``DIR/report.md`` with ``DIR/figures/*.png``.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError

from zenfdi.errors import ScenarioError, ZenfdiError
from zenfdi.scenario import Scenario, Strict, describe_validation_error, read_yaml, scenario_from_dict, set_dotted


class CampaignInterrupted(ZenfdiError):
    """Ctrl-C during a campaign: finished runs are kept."""


class CampaignSpec(Strict):
    name: str
    base: str  # scenario file, relative to the campaign file
    runner: Literal["emulator", "lockstep"] = "lockstep"
    seeds: list[int] = Field(default=[0], min_length=1)
    sweep: dict[str, list[Any]] = {}  # dotted scenario field -> values; the grid is their product
    set: dict[str, Any] = {}  # fixed overrides of the base scenario
    margins: list[float] = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]  # threshold multipliers for the margin sweep


@dataclass(frozen=True)
class Run:
    point: int
    params: dict[str, Any]
    seed: int
    scenario: Scenario

    @property
    def name(self) -> str:
        label = "_".join(f"{key.rsplit('.', 1)[-1]}={value}" for key, value in self.params.items())
        safe = "".join(c if c.isalnum() or c in "=._-" else "-" for c in label)[:80]
        return f"p{self.point:02d}" + (f"-{safe}" if safe else "")


def load_campaign(path: Path) -> tuple[CampaignSpec, list[Run]]:
    """Read the campaign and build (and validate) every run before anything runs."""
    data = read_yaml(path)
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"campaign {describe_validation_error(exc)}") from None
    base_path = (path.parent / spec.base).resolve()
    base = read_yaml(base_path)
    for dotted, value in spec.set.items():
        base = set_dotted(base, dotted, value)
    for dotted, values in spec.sweep.items():
        if not values:
            raise ScenarioError(f"sweep.{dotted}: expected a non-empty list of values but found []")
    fields = list(spec.sweep)
    runs: list[Run] = []
    for point, values in enumerate(itertools.product(*(spec.sweep[f] for f in fields))):
        params = dict(zip(fields, values))
        data_point = base
        for dotted, value in params.items():
            data_point = set_dotted(data_point, dotted, value)
        for seed in spec.seeds:
            try:
                scenario = scenario_from_dict(set_dotted(data_point, "seed", seed), base_dir=base_path.parent)
            except ScenarioError as exc:
                where = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "the base scenario"
                raise ScenarioError(f"sweep ({where}): {exc}") from None
            runs.append(Run(point=point, params=params, seed=seed, scenario=scenario))
    return spec, runs


def run_dir(out: Path, run: Run) -> Path:
    return out / "runs" / run.name / f"seed-{run.seed}"


_running: set[subprocess.Popen] = set()  # runs in flight, to be interrupted with the campaign
_running_lock = threading.Lock()
_interrupted = threading.Event()


def execute(run: Run, out: Path, runner: str) -> tuple[Run, str | None]:
    """One run in a subprocess, into a temporary folder renamed when it has finished."""
    if _interrupted.is_set():
        return run, None
    final = run_dir(out, run)
    temporary = final.parent / f".tmp-seed-{run.seed}"
    shutil.rmtree(temporary, ignore_errors=True)
    temporary.mkdir(parents=True)
    source = temporary / "input.yaml"
    source.write_text(yaml.safe_dump(run.scenario.model_dump(mode="json"), sort_keys=False))
    command = "run" if runner == "emulator" else "simulate"
    process = subprocess.Popen(
        [sys.executable, "-m", "zenfdi", command, str(source), "--out", str(temporary), "--no-figures"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    with _running_lock:
        _running.add(process)
    try:
        stdout, stderr = process.communicate()
    finally:
        with _running_lock:
            _running.discard(process)
    if _interrupted.is_set():
        return run, None  # left in its temporary folder: the next campaign run does it again
    if process.returncode != 0 or not (temporary / "summary.json").exists():
        lines = (stderr or stdout).strip().splitlines()
        return run, f"{run.name} seed {run.seed}: exit {process.returncode}: {lines[-1] if lines else 'no output'}"
    source.unlink()
    os.replace(temporary, final)
    return run, None


def run_campaign(path: Path, out: Path, runner: str | None = None, jobs: int = 1, progress: bool = True) -> dict[str, Any]:
    spec, runs = load_campaign(path)
    runner = runner or spec.runner
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.yaml").write_text(yaml.safe_dump({**spec.model_dump(), "runner": runner}, sort_keys=False))
    todo = [r for r in runs if not (run_dir(out, r) / "summary.json").exists()]
    failures: list[str] = []
    if todo:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=spec.name, unit="run", disable=not progress)
        _interrupted.clear()
        pool = ThreadPoolExecutor(max_workers=max(1, jobs))
        try:
            futures = [pool.submit(execute, r, out, runner) for r in todo]
            for future in as_completed(futures):
                _, error = future.result()
                if error:
                    failures.append(error)
                    bar.write(f"failed: {error}")
                bar.update(1)
        except KeyboardInterrupt:
            # stop queued runs and the ones in flight; what finished stays, the rest is redone on resume
            _interrupted.set()
            pool.shutdown(wait=False, cancel_futures=True)
            with _running_lock:
                for process in _running:
                    process.send_signal(signal.SIGINT)
            pool.shutdown(wait=True)
            bar.close()
            done = sum((run_dir(out, r) / "summary.json").exists() for r in runs)
            raise CampaignInterrupted(f"interrupted: {done} of {len(runs)} runs are finished and kept; rerun the same command to resume")
        pool.shutdown(wait=True)
        bar.close()
    rows = table_rows(spec, runs, out)
    write_csv(rows, out / "campaign.csv")
    report(spec, runs, rows, out, runner)
    return {"runs": len(runs), "ran": len(todo), "failures": failures, "rows": len(rows)}


# --- table ----------------------------------------------------------------------------------------


def _links(summary: dict[str, Any]) -> dict[str, float | None]:
    links = list(summary.get("network", {}).get("links", {}).values())
    loss = [l["measured_loss"] for l in links if l.get("measured_loss") is not None]
    delay = [l["delay_s"]["p50"] for l in links if l.get("delay_s") and l["delay_s"]["p50"] is not None]
    age = [l["age_s"]["p99"] for l in links if l.get("age_s") and l["age_s"]["p99"] is not None]
    return {
        "measured_loss": statistics.mean(loss) if loss else None,
        "measured_delay_p50_s": statistics.median(delay) if delay else None,
        "y_age_p99_s": max(age) if age else None,
    }


def table_rows(spec: CampaignSpec, runs: list[Run], out: Path) -> list[dict[str, Any]]:
    rows = []
    for run in runs:
        path = run_dir(out, run) / "summary.json"
        if not path.exists():
            continue
        summary = json.loads(path.read_text())
        common = {"point": run.name, **run.params, "seed": run.seed, "runner": summary["runner"],
                  "threshold": summary["threshold"], "false_alarms": len(summary["false_alarms"]),
                  "false_alarm_rate_per_robot_hour": summary["false_alarm_rate_per_robot_hour"],
                  "false_alarms_while_impaired": summary.get("false_alarms_while_impaired"),
                  "missed_tick_fraction": (summary.get("timing") or {}).get("missed_tick_fraction"), **_links(summary)}
        for fault in summary["faults"] or [None]:
            row = dict(common)
            if fault is not None:
                detected = [t for t in fault["detected_by"].values() if t is not None]
                row.update({
                    "fault_robot": fault["robot"], "fault_kind": fault["kind"], "fault_start": fault["start"],
                    "detected_by_any": fault["detected_by_any"], "detected_by_all": fault["detected_by_all"],
                    "observers_detecting": len(detected), "isolation_correct": fault["isolation_correct"],
                    "delay_first_s": fault["delay"]["first"], "delay_median_s": fault["delay"]["median"],
                    "delay_last_s": fault["delay"]["last"],
                    "time_to_clear_median_s": (fault.get("time_to_clear") or {}).get("median"),
                })
            rows.append(row)
    return rows


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


# --- margin sweep ---------------------------------------------------------------------------------


def margin_sweep(runs: list[Run], out: Path, margins: list[float]) -> list[dict[str, float]]:
    """Replay every run's traces with the thresholds scaled by each margin, through the same alarm
    decision (30) and scoring as a run: false-alarm rate and detection rate per margin."""
    from zenfdi.agents.alarms import decide_alarms, initial_alarm_state
    from zenfdi.orchestrator.scoring import score

    totals = {m: {"false_alarms": 0, "robot_hours": 0.0, "faults": 0, "detected_by_all": 0, "delays": []} for m in margins}
    for run in runs:
        folder = run_dir(out, run)
        if not (folder / "summary.json").exists():
            continue
        scenario = run.scenario
        faults = json.loads((folder / "summary.json").read_text())["faults"]
        traces = {}
        for i in range(1, scenario.robots.count + 1):
            trace_path = folder / "traces" / f"observer-{i}.npz"
            if trace_path.exists():
                with np.load(trace_path) as trace:
                    traces[i] = (trace["t"], trace["residual"], trace["threshold"])
        dt, hold = scenario.agent_dt, scenario.thresholds.clear_hold
        for margin in margins:
            events = []
            for i, (times, residual, threshold) in traces.items():
                state = initial_alarm_state(scenario.robots.count)
                for t, r, mu in zip(times, residual, margin * threshold):
                    state, raised, cleared = decide_alarms(state, r, mu, dt, hold)
                    events += [{"t": float(t), "observer": i, "target": int(k) + 1, "raised": True} for k in raised]
                    events += [{"t": float(t), "observer": i, "target": int(k) + 1, "raised": False} for k in cleared]
            scored = score([{k: f[k] for k in ("robot", "kind", "start", "end")} for f in faults], events,
                           scenario.robots.count, scenario.duration)
            total = totals[margin]
            total["false_alarms"] += len(scored["false_alarms"])
            total["robot_hours"] += scenario.robots.count * scenario.duration / 3600
            for fault in scored["faults"]:
                total["faults"] += 1
                total["detected_by_all"] += fault["detected_by_all"]
                if fault["delay"]["median"] is not None:
                    total["delays"].append(fault["delay"]["median"])
    return [
        {
            "margin": m,
            "false_alarm_rate_per_robot_hour": t["false_alarms"] / t["robot_hours"] if t["robot_hours"] else 0.0,
            "false_alarms": t["false_alarms"],
            "detection_rate": t["detected_by_all"] / t["faults"] if t["faults"] else float("nan"),
            "median_delay_s": statistics.median(t["delays"]) if t["delays"] else float("nan"),
        }
        for m, t in totals.items()
    ]


# --- report ---------------------------------------------------------------------------------------


def _grouped(rows: list[dict[str, Any]], x: str, series: str | None, robot: int, value: str, reducer) -> dict:
    groups: dict[Any, dict[Any, list]] = {}
    for row in rows:
        if row.get("fault_robot") != robot:
            continue
        key = row.get(series) if series else "all"
        groups.setdefault(key, {}).setdefault(row[x], []).append(row.get(value))
    return {k: {xv: reducer([v for v in vs if v is not None]) for xv, vs in sorted(g.items())} for k, g in groups.items()}


def _rate(values: list) -> float:
    return float(np.mean([bool(v) for v in values])) if values else float("nan")


def _median(values: list) -> float:
    return float(np.median(values)) if values else float("nan")


def report(spec: CampaignSpec, runs: list[Run], rows: list[dict[str, Any]], out: Path, runner: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    fields = [f for f in spec.sweep if f != "thresholds.mode"]  # the mode is a facet, not an axis
    fault_robots = sorted({r["fault_robot"] for r in rows if r.get("fault_robot") is not None})
    kinds = {r["fault_robot"]: r["fault_kind"] for r in rows if r.get("fault_robot") is not None}
    modes = sorted({r["threshold"] for r in rows})
    axes_pairs = ([(fields[0], fields[1] if len(fields) > 1 else None)] + ([(fields[1], fields[0])] if len(fields) > 1 else [])) if fields else []
    images: list[str] = []
    for mode in modes:
        mode_rows = [r for r in rows if r["threshold"] == mode]
        for x, series in axes_pairs:
            fig, axes = plt.subplots(2, max(1, len(fault_robots)), figsize=(5 * max(1, len(fault_robots)), 6.5), squeeze=False)
            for col, robot in enumerate(fault_robots):
                for row_index, (value, reducer, label) in enumerate((("detected_by_all", _rate, "detected by all observers"),
                                                                     ("delay_median_s", _median, "median detection delay [s]"))):
                    ax = axes[row_index, col]
                    for key, points in _grouped(mode_rows, x, series, robot, value, reducer).items():
                        ax.plot(list(points), list(points.values()), "o-", label=f"{series.rsplit('.', 1)[-1]}={key}" if series else None)
                    ax.set_xlabel(x)
                    ax.set_ylabel(label)
                    ax.set_title(f"robot {robot} ({kinds[robot]}), {mode} thresholds", fontsize=9)
                    if series:
                        ax.legend(fontsize=7)
            fig.tight_layout()
            name = f"detection-vs-{x.rsplit('.', 1)[-1]}" + (f"-{mode}" if len(modes) > 1 else "") + ".png"
            fig.savefig(figures / name, dpi=100)
            plt.close(fig)
            images.append(name)
    # false alarms per point
    per_point: dict[str, list[dict]] = {}
    for row in rows:
        per_point.setdefault(row["point"], []).append(row)
    seen_runs = {(r["point"], r["seed"]): r for r in rows}
    fa = {}
    for (point, _seed), row in seen_runs.items():
        fa.setdefault(point, []).append(row["false_alarm_rate_per_robot_hour"])
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.bar(range(len(fa)), [np.mean(v) for v in fa.values()])
    ax.set_xticks(range(len(fa)), list(fa), rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("false alarms per robot-hour")
    fig.tight_layout()
    fig.savefig(figures / "false-alarms.png", dpi=100)
    plt.close(fig)
    images.append("false-alarms.png")
    sweeps = {mode: margin_sweep([r for r in runs if r.scenario.thresholds.mode == mode], out, spec.margins) for mode in modes}
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    twin = ax.twinx()
    for index, (mode, margins) in enumerate(sweeps.items()):
        ax.plot([m["margin"] for m in margins], [m["false_alarm_rate_per_robot_hour"] for m in margins], "o-", color=f"C{3 + index}",
                label=f"{mode}: false alarms / robot-hour")
        twin.plot([m["margin"] for m in margins], [m["detection_rate"] for m in margins], "s--", color=f"C{index}",
                  label=f"{mode}: detected by all")
    ax.set_xlabel("threshold margin (multiplier of mu)")
    ax.set_ylabel("false alarms per robot-hour (o, solid)")
    ax.set_yscale("symlog", linthresh=1.0)
    twin.set_ylabel("faults detected by all observers (s, dashed)")
    twin.set_ylim(0, 1.05)
    fig.tight_layout()
    fig.legend(fontsize=7, loc="lower center", ncol=2)
    fig.subplots_adjust(bottom=0.38)
    fig.savefig(figures / "margin-sweep.png", dpi=100)
    plt.close(fig)
    images.append("margin-sweep.png")

    lines = [f"# Campaign `{spec.name}`", "",
             f"Base scenario `{spec.base}`, runner **{runner}**, seeds {spec.seeds}, "
             f"{len(runs)} runs ({len({(r['point'], r['seed']) for r in rows})} with results).", ""]
    if spec.sweep:
        lines += ["Sweep: " + "; ".join(f"`{k}` ∈ {v}" for k, v in spec.sweep.items()), ""]
    lines += ["## Per grid point (means over seeds)", "",
              "| point | " + " | ".join(f"robot {r} detected by all | robot {r} median delay s" for r in fault_robots)
              + " | false alarms / robot-hour | measured loss | measured delay p50 ms | y age p99 ms |",
              "|---|" + "---|---|" * len(fault_robots) + "---|---|---|---|"]
    for point, point_rows in per_point.items():
        cells = []
        for robot in fault_robots:
            mine = [r for r in point_rows if r.get("fault_robot") == robot]
            cells += [f"{_rate([r['detected_by_all'] for r in mine]):.2f}",
                      f"{_median([r['delay_median_s'] for r in mine if r['delay_median_s'] is not None]):.2f}"]
        unique = {r["seed"]: r for r in point_rows}.values()
        mean = lambda key, scale=1.0: np.mean([r[key] * scale for r in unique if r.get(key) is not None]) if any(r.get(key) is not None for r in unique) else float("nan")  # noqa: E731
        lines.append(f"| {point} | " + " | ".join(cells) + f" | {mean('false_alarm_rate_per_robot_hour'):.1f} | "
                     f"{mean('measured_loss'):.3f} | {mean('measured_delay_p50_s', 1e3):.1f} | {mean('y_age_p99_s', 1e3):.1f} |")
    lines += ["", "## Threshold margin against false alarms", "",
              "The runs' traces replayed with μ scaled by each margin through the same decision rule (30) "
              "and scoring (a margin below 1 gives up the rigorous guarantee of the `exact` mode).", "",
              "| thresholds | margin | false alarms / robot-hour | faults detected by all | median delay s |", "|---|---|---|---|---|"]
    lines += [f"| {mode} | {m['margin']} | {m['false_alarm_rate_per_robot_hour']:.1f} | {m['detection_rate']:.2f} | {m['median_delay_s']:.2f} |"
              for mode, margins in sweeps.items() for m in margins]
    lines += ["", "## Figures", ""] + [f"![{name}](figures/{name})" for name in images] + [
        "", "Per-run results: `runs/<point>/seed-<s>/`; every run and fault as a row: `campaign.csv`.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
