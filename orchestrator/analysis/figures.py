"""The paper's kinds of figure, rendered from a results folder alone (so ``zenfdi plot DIR`` can redo them).

- ``paths.png``: robot paths and the desired centroid (Figs. 2, 9);
- ``errors.png``: norm of the estimation error and of the centroid and formation task errors (Figs. 4, 10, 11);
- ``residuals-robot-<k>.png``: ||Gamma_k r_i|| against mu_ik for every observer i (Figs. 5-7, 12-13).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from zenfdi.agents.tasks import TaskReference, task_jacobian
from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.results import read_summary
from zenfdi.scenario import Scenario, load_scenario

Trace = dict[str, np.ndarray]
MAX_PANELS = 8  # observers shown one per panel; above, overlaid in one panel
MAX_MONITORED = 12  # robots given a residual figure each; above, the faulty ones and robot 1


@dataclass(frozen=True)
class Window:
    """A fault's robot and [start, end) in s (end None: to the end of the run)."""

    robot: int
    start: float
    end: float | None


def load_trace(path: Path) -> Trace | None:
    if not path.exists():
        return None
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def fault_windows(out: Path, scenario: Scenario) -> list[Window]:
    """From the summary (injected faults included) if there is one, else from the scenario."""
    if (out / "summary.json").exists():
        return [Window(f.robot, f.start, f.end) for f in read_summary(out / "summary.json").faults]
    return [Window(f.robot, f.start, f.end) for f in scenario.faults]


def render_figures(out: Path) -> list[Path]:
    out = Path(out)
    if not (out / "scenario.yaml").exists():
        raise ZenfdiError(f"{out}: expected a results folder with scenario.yaml but found none")
    scenario = load_scenario(out / "scenario.yaml")
    count = scenario.robots.count
    plant = load_trace(out / "traces" / "plant.npz")
    observers = {i: load_trace(out / "traces" / f"observer-{i}.npz") for i in range(1, count + 1)}
    present = {i: trace for i, trace in observers.items() if trace is not None and len(trace["t"])}
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    windows = fault_windows(out, scenario)
    written: list[Path] = []
    if plant is not None and len(plant["t"]):
        written.append(paths_figure(scenario, plant, figures / "paths.png"))
        written.append(errors_figure(scenario, plant, present, windows, figures / "errors.png"))
    if present:
        for k in monitored_robots(count, windows):
            path = figures / f"residuals-robot-{k}.png"
            if len(present) > MAX_PANELS:
                written.append(overlaid_residuals_figure(scenario, present, k, windows, path))
            else:
                written.append(residuals_figure(scenario, present, k, windows, path))
    return written


def paths_figure(scenario: Scenario, plant: Trace, path: Path) -> Path:
    count = scenario.robots.count
    reference = TaskReference.compile(scenario.task, count)
    fig, ax = plt.subplots(figsize=(7, 5))
    centroid = np.array([reference.at(t)[0][0] for t in plant["t"][::10]])
    ax.plot(centroid[:, 0], centroid[:, 1], "k--", lw=1, label="desired centroid")
    for i in range(count):
        points = plant["points"][:, i]
        (line,) = ax.plot(points[:, 0], points[:, 1], lw=1.2, label=f"robot {i + 1}")
        ax.plot(*points[0], "x", color=line.get_color())
        ax.plot(*points[-1], "D", color=line.get_color(), ms=4)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    ax.set_title(f"{scenario.name}: paths (x start, diamond end)")
    return save(fig, path)


def errors_figure(
    scenario: Scenario, plant: Trace, observers: dict[int, Trace], windows: Sequence[Window], path: Path
) -> Path:
    count = scenario.robots.count
    reference = TaskReference.compile(scenario.task, count)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    t = plant["t"]
    sigma = np.array([task_jacobian(x) for x in plant["points"]])
    sigma_d = np.array([reference.at(ti)[0] for ti in t])
    axes[1].plot(t, np.linalg.norm(sigma_d[:, 0] - sigma[:, 0], axis=1))
    axes[1].set_ylabel("||centroid error|| [m]")
    axes[2].plot(t, np.linalg.norm((sigma_d[:, 1:] - sigma[:, 1:]).reshape(len(t), -1), axis=1))
    axes[2].set_ylabel("||formation error|| [m]")
    total: tuple[np.ndarray, np.ndarray] | None = None
    for trace in observers.values():
        index = np.clip(np.searchsorted(t, trace["t"] - 1e-9), 0, len(t) - 1)
        error = np.linalg.norm((trace["x_hat"] - plant["points"][index]).reshape(len(index), -1), axis=1)
        axes[0].plot(trace["t"], error, lw=0.6, alpha=0.6)
        same_grid = total is not None and len(total[0]) == len(error)
        total = (total[0], total[1] + error**2) if same_grid and total is not None else (trace["t"], error**2)
    if total is not None:
        axes[0].plot(total[0], np.sqrt(total[1]), "k", lw=1.4, label="all observers")
        axes[0].legend(fontsize=7)
    axes[0].set_ylabel("||x_hat - x|| [m]")
    axes[0].set_yscale("log")
    axes[2].set_xlabel("t [s]")
    shade_faults(axes, windows, None, scenario.duration)
    return save(fig, path)


def residuals_figure(
    scenario: Scenario, observers: dict[int, Trace], k: int, windows: Sequence[Window], path: Path
) -> Path:
    fig, axes = plt.subplots(len(observers), 1, figsize=(7, 1.6 * len(observers) + 0.8), sharex=True, squeeze=False)
    for ax, (i, trace) in zip(axes[:, 0], observers.items(), strict=True):
        residual, threshold = trace["residual"][:, k - 1], trace["threshold"][:, k - 1]
        ax.plot(trace["t"], residual, lw=0.8, label=f"||r_{k}|| by robot {i}")
        ax.plot(trace["t"], threshold, "--", lw=0.9, label="threshold")
        top = max(float(np.percentile(residual, 99.5)), float(np.median(threshold))) * 2.5
        ax.set_ylim(0, top or 1.0)
        ax.set_ylabel(f"obs {i} [m]", fontsize=8)
        ax.legend(fontsize=6, loc="upper left")
    shade_faults(axes[:, 0], windows, k, scenario.duration)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{scenario.name}: residual on robot {k} ({scenario.thresholds.mode} threshold)", fontsize=10)
    return save(fig, path)


def monitored_robots(count: int, windows: Sequence[Window]) -> list[int]:
    """Every robot for small teams; for large ones robot 1 (healthy reference) and the faulty ones."""
    if count <= MAX_MONITORED:
        return list(range(1, count + 1))
    return sorted({1} | {w.robot for w in windows})


def overlaid_residuals_figure(
    scenario: Scenario, observers: dict[int, Trace], k: int, windows: Sequence[Window], path: Path
) -> Path:
    """Large teams: residual / threshold of every observer, overlaid (above 1 means flagged)."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for trace in observers.values():
        ratio = trace["residual"][:, k - 1] / np.maximum(trace["threshold"][:, k - 1], 1e-12)
        ax.plot(trace["t"], ratio, lw=0.5, alpha=0.6)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="threshold")
    ax.set_ylabel(f"||r_{k}|| / mu_i{k}")
    ax.set_xlabel("t [s]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    shade_faults([ax], windows, k, scenario.duration)
    ax.set_title(f"{scenario.name}: residual on robot {k} over threshold, all {len(observers)} observers", fontsize=10)
    return save(fig, path)


def shade_faults(axes: Any, windows: Sequence[Window], robot: int | None, duration: float) -> None:
    """Shade fault windows (all faults, or those of ``robot``) without widening the time axis."""
    for window in windows:
        if robot is not None and window.robot != robot:
            continue
        end = window.end if window.end is not None else duration
        for ax in np.ravel(axes):
            ax.axvspan(window.start, end, color="red", alpha=0.08, lw=0)
    for ax in np.ravel(axes):
        ax.set_xlim(0, duration)


def save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
