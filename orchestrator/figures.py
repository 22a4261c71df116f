"""The paper's kinds of figure, rendered from a results folder alone (so ``zenfdi plot DIR`` can redo them).

- ``paths.png``: robot paths and the desired centroid (Figs. 2, 9);
- ``errors.png``: norm of the estimation error and of the centroid and formation task errors (Figs. 4, 10, 11);
- ``residuals-robot-<k>.png``: ||Gamma_k r_i|| against mu_ik for every observer i (Figs. 5-7, 12-13).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from zenfdi.agents.tasks import task_jacobian, task_reference  # noqa: E402
from zenfdi.errors import ZenfdiError  # noqa: E402
from zenfdi.scenario import load_scenario  # noqa: E402


def _load(path: Path) -> dict[str, np.ndarray] | None:
    if not path.exists():
        return None
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def render_figures(out: Path) -> list[Path]:
    out = Path(out)
    if not (out / "scenario.yaml").exists():
        raise ZenfdiError(f"{out}: expected a results folder with scenario.yaml but found none")
    scenario = load_scenario(out / "scenario.yaml")
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    count = scenario.robots.count
    plant = _load(out / "traces" / "plant.npz")
    observers = {i: _load(out / "traces" / f"observer-{i}.npz") for i in range(1, count + 1)}
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    written: list[Path] = []
    faults = summary.get("faults", [f.model_dump(mode="json") for f in scenario.faults])

    if plant is not None and len(plant["t"]):
        fig, ax = plt.subplots(figsize=(7, 5))
        centroid = np.array([task_reference(scenario.task, count, t)[0][0] for t in plant["t"][::10]])
        ax.plot(centroid[:, 0], centroid[:, 1], "k--", lw=1, label="desired centroid")
        for i in range(count):
            path = plant["points"][:, i]
            line, = ax.plot(path[:, 0], path[:, 1], lw=1.2, label=f"robot {i + 1}")
            ax.plot(*path[0], "x", color=line.get_color())
            ax.plot(*path[-1], "D", color=line.get_color(), ms=4)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
        ax.set_title(f"{scenario.name}: paths (x start, diamond end)")
        written.append(_save(fig, figures / "paths.png"))

        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        t = plant["t"]
        sigma = np.array([task_jacobian(x) for x in plant["points"]])
        sigma_d = np.array([task_reference(scenario.task, count, ti)[0] for ti in t])
        axes[1].plot(t, np.linalg.norm(sigma_d[:, 0] - sigma[:, 0], axis=1))
        axes[1].set_ylabel("||centroid error|| [m]")
        axes[2].plot(t, np.linalg.norm((sigma_d[:, 1:] - sigma[:, 1:]).reshape(len(t), -1), axis=1))
        axes[2].set_ylabel("||formation error|| [m]")
        total = None
        for i, trace in observers.items():
            if trace is None or not len(trace["t"]):
                continue
            index = np.clip(np.searchsorted(t, trace["t"] - 1e-9), 0, len(t) - 1)
            error = np.linalg.norm((trace["x_hat"] - plant["points"][index]).reshape(len(index), -1), axis=1)
            axes[0].plot(trace["t"], error, lw=0.6, alpha=0.6)
            total = (trace["t"], error**2) if total is None or len(total[0]) != len(error) else (total[0], total[1] + error**2)
        if total is not None:
            axes[0].plot(total[0], np.sqrt(total[1]), "k", lw=1.4, label="all observers")
            axes[0].legend(fontsize=7)
        axes[0].set_ylabel("||x_hat - x|| [m]")
        axes[0].set_yscale("log")
        axes[2].set_xlabel("t [s]")
        _shade_faults(axes, faults, None, scenario.duration)
        written.append(_save(fig, figures / "errors.png"))

    present = {i: tr for i, tr in observers.items() if tr is not None and len(tr["t"])}
    for k in monitored_robots(count, faults):
        if not present:
            break
        if len(present) > MAX_PANELS:
            written.append(_overlaid_residuals(scenario, present, k, faults, figures))
            continue
        fig, axes = plt.subplots(len(present), 1, figsize=(7, 1.6 * len(present) + 0.8), sharex=True, squeeze=False)
        for ax, (i, trace) in zip(axes[:, 0], present.items()):
            ax.plot(trace["t"], trace["residual"][:, k - 1], lw=0.8, label=f"||r_{k}|| by robot {i}")
            ax.plot(trace["t"], trace["threshold"][:, k - 1], "--", lw=0.9, label="threshold")
            top = max(float(np.percentile(trace["residual"][:, k - 1], 99.5)), float(np.median(trace["threshold"][:, k - 1]))) * 2.5
            ax.set_ylim(0, top or 1.0)
            ax.set_ylabel(f"obs {i} [m]", fontsize=8)
            ax.legend(fontsize=6, loc="upper left")
        _shade_faults(axes[:, 0], faults, k, scenario.duration)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{scenario.name}: residual on robot {k} ({scenario.thresholds.mode} threshold)", fontsize=10)
        written.append(_save(fig, figures / f"residuals-robot-{k}.png"))
    return written


MAX_PANELS = 8  # observers shown one per panel; above, overlaid in one panel
MAX_MONITORED = 12  # robots given a residual figure each; above, the faulty ones and robot 1


def monitored_robots(count: int, faults: list[dict]) -> list[int]:
    """Every robot for small teams; for large ones robot 1 (healthy reference) and the faulty ones."""
    if count <= MAX_MONITORED:
        return list(range(1, count + 1))
    return sorted({1} | {f["robot"] for f in faults})


def _overlaid_residuals(scenario, present: dict, k: int, faults: list[dict], figures: Path) -> Path:
    """Large teams: residual / threshold of every observer, overlaid (above 1 means flagged)."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i, trace in present.items():
        ratio = trace["residual"][:, k - 1] / np.maximum(trace["threshold"][:, k - 1], 1e-12)
        ax.plot(trace["t"], ratio, lw=0.5, alpha=0.6)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="threshold")
    ax.set_ylabel(f"||r_{k}|| / mu_i{k}")
    ax.set_xlabel("t [s]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    _shade_faults([ax], faults, k, scenario.duration)
    ax.set_title(f"{scenario.name}: residual on robot {k} over threshold, all {len(present)} observers", fontsize=10)
    return _save(fig, figures / f"residuals-robot-{k}.png")


def _shade_faults(axes, faults: list[dict], robot: int | None, duration: float) -> None:
    """Shade fault windows (all faults, or those of ``robot``) without widening the time axis."""
    for fault in faults:
        if robot is not None and fault["robot"] != robot:
            continue
        end = fault["end"] if fault.get("end") is not None else duration
        for ax in np.ravel(axes):
            ax.axvspan(fault["start"], end, color="red", alpha=0.08, lw=0)
    for ax in np.ravel(axes):
        ax.set_xlim(0, duration)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
