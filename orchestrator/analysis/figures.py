"""The paper's kinds of figure, rendered from a results folder alone (so ``zenfdi plot DIR`` can redo them).

- ``paths.png``: robot paths and the desired centroid (Figs. 2, 9);
- ``errors.png``: norm of the estimation error and of the centroid and formation task errors (Figs. 4, 10, 11);
- ``residuals-robot-<k>.png``: ||Gamma_k r_i|| against mu_ik for every observer i (Figs. 5-7, 12-13).

The traces are read once, in blocks (:func:`~zenfdi.orchestrator.results.traces.iter_trace`), and every series
is reduced as it streams past to an :class:`~zenfdi.orchestrator.analysis.reduce.Envelope` of
:data:`BINS` time bins (finer than the figures' pixel columns, so the lines look as the full series
would) and paths to at most :data:`PATH_POINTS` points per robot: the memory a figure takes is fixed by
the figure and the team, not by the length of the run. Figures are drawn in parallel processes where
the host has the cores.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import current_process, get_context
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from zenfdi.agents.tasks import TaskReference, task_jacobian
from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.analysis.reduce import Envelope
from zenfdi.orchestrator.results.summary import AlarmRecord, read_summary
from zenfdi.orchestrator.results.traces import Batch, iter_trace, trace_rows
from zenfdi.scenario import Scenario, load_scenario

MAX_PANELS = 8  # observers shown one per panel; above, overlaid in one panel
MAX_MONITORED = 12  # robots given a residual figure each; above, the faulty ones and robot 1
BINS = 2000  # time bins per line: a figure's plot area is narrower than 800 pixel columns
PATH_POINTS = 4000  # points per robot path at most (every n-th pose, first and last always)
READ_BYTES = 16 * 2**20  # B of trace rows held at a time while reading
ALIGN_S = 1e-9  # s: an estimate at t is compared with the first pose at t - ALIGN_S or later
PLANT_FIELDS = ("t", "points")
OBSERVER_FIELDS = ("t", "x_hat", "residual", "threshold")


@dataclass(frozen=True)
class Window:
    """A fault's robot and [start, end) in s (end None: to the end of the run)."""

    robot: int
    start: float
    end: float | None
    kind: str = "fault"

    def label(self) -> str:
        until = f"{self.start:g}-{self.end:g} s" if self.end is not None else f"from {self.start:g} s"
        return f"robot {self.robot} {self.kind} fault, {until}"


def fault_windows(out: Path, scenario: Scenario) -> list[Window]:
    """From the summary (injected faults included) if there is one, else from the scenario."""
    if (out / "summary.json").exists():
        return [Window(f.robot, f.start, f.end, f.kind) for f in read_summary(out / "summary.json").faults]
    return [Window(f.robot, f.start, f.end, f.kind) for f in scenario.faults]


MAX_ALARM_MARKS = 40  # alarm raises drawn per panel at most (the first ones)


def robot_alarm_raises(out: Path) -> dict[tuple[int, int], list[float]]:
    """(observer, target) -> times at which the observer raised its alarm on the target, from
    ``alarms.jsonl`` (communication alarms skipped); empty when the run has no alarm log."""
    path = out / "alarms.jsonl"
    raises: dict[tuple[int, int], list[float]] = {}
    if not path.is_file():
        return raises
    with path.open() as lines:
        for line in lines:
            if '"kind":"robot"' not in line:
                continue
            try:
                record = AlarmRecord.model_validate_json(line)
            except ValueError:
                continue  # a line cut by a crash: the figures show what is readable
            if record.raised:
                mine = raises.setdefault((record.observer, record.target), [])
                if len(mine) < MAX_ALARM_MARKS:
                    mine.append(record.t)
    return raises


def monitored_robots(count: int, windows: Sequence[Window]) -> list[int]:
    """Every robot for small teams; for large ones robot 1 (healthy reference) and the faulty ones."""
    if count <= MAX_MONITORED:
        return list(range(1, count + 1))
    return sorted({1} | {w.robot for w in windows})


@dataclass
class ObserverSeries:
    """One observer's series, reduced: residual and threshold of each monitored robot (columns
    ``2 m`` and ``2 m + 1`` for the m-th monitored robot), or their ratio when
    observers are overlaid; and its estimation error, when there is a plant trace to compare with."""

    residuals: Envelope
    error: Envelope


@dataclass
class Reduced:
    """What the figures of a run draw, reduced (see the module docstring)."""

    scenario: Scenario
    monitored: list[int]
    overlaid: bool
    observers: dict[int, ObserverSeries] = field(default_factory=dict)
    task_errors: Envelope | None = None  # columns: ||centroid error||, ||formation error|| (m)
    path_t: np.ndarray | None = None  # (P,) s
    path_points: np.ndarray | None = None  # (P, N, 2) m
    raises: dict[tuple[int, int], list[float]] = field(default_factory=dict)  # (observer, target) -> t


def render_figures(out: Path, workers: int | None = None) -> list[Path]:
    """Every figure of a results folder, in ``out/figures``. ``workers``: processes drawing them
    (default: one per core, at most 4; 1 draws in this process)."""
    out = Path(out)
    if not (out / "scenario.yaml").exists():
        raise ZenfdiError(f"{out}: expected a results folder with scenario.yaml but found none")
    scenario = load_scenario(out / "scenario.yaml")
    windows = fault_windows(out, scenario)
    reduced = reduce_traces(out / "traces", scenario, windows)
    reduced.raises = robot_alarm_raises(out)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    jobs: list[tuple[str, Path, int]] = []
    if reduced.task_errors is not None:
        jobs += [("paths", figures / "paths.png", 0), ("errors", figures / "errors.png", 0)]
    if reduced.observers:
        jobs += [("residuals", figures / f"residuals-robot-{k}.png", k) for k in reduced.monitored]
    workers = min(4, os.cpu_count() or 1) if workers is None else workers
    if current_process().daemon:  # e.g. a Dask worker: a daemonic process may not have children
        workers = 1
    if workers <= 1 or len(jobs) <= 1:
        return [draw(reduced, windows, job) for job in jobs]
    # forked workers inherit the reduced series (a forked process's arguments are not pickled)
    with ProcessPoolExecutor(
        min(workers, len(jobs)), mp_context=get_context("fork"), initializer=_hold, initargs=(reduced, windows)
    ) as pool:
        return list(pool.map(_draw_held, jobs))


_HELD: dict[str, tuple[Reduced, Sequence[Window]]] = {}


def _hold(reduced: Reduced, windows: Sequence[Window]) -> None:
    _HELD["run"] = (reduced, windows)


def _draw_held(job: tuple[str, Path, int]) -> Path:
    return draw(*_HELD["run"], job)


def draw(reduced: Reduced, windows: Sequence[Window], job: tuple[str, Path, int]) -> Path:
    kind, path, robot = job
    if kind == "paths":
        return paths_figure(reduced, path, windows)
    if kind == "errors":
        return errors_figure(reduced, windows, path)
    if reduced.overlaid:
        return overlaid_residuals_figure(reduced, robot, windows, path)
    return residuals_figure(reduced, robot, windows, path)


# --- reading and reducing -------------------------------------------------------------------------


def reduce_traces(traces: Path, scenario: Scenario, windows: Sequence[Window]) -> Reduced:
    """One pass over the traces of a run, in blocks, into the series the figures draw."""
    count = scenario.robots.count
    observer_files = {i: traces / f"observer-{i}.npz" for i in range(1, count + 1)}
    observer_files = {i: path for i, path in observer_files.items() if path.is_file() and trace_rows(path)}
    plant_file = traces / "plant.npz"
    has_plant = plant_file.is_file() and trace_rows(plant_file) > 0
    reduced = Reduced(scenario, monitored_robots(count, windows), overlaid=len(observer_files) > MAX_PANELS)
    span = (0.0, scenario.duration)
    columns = len(reduced.monitored) * (1 if reduced.overlaid else 2)
    for i in observer_files:
        reduced.observers[i] = ObserverSeries(
            residuals=Envelope(*span, BINS, columns),
            error=Envelope(*span, BINS, 1),
        )
    if not has_plant:
        for i, path in observer_files.items():
            for rows in iter_trace(path, OBSERVER_FIELDS[:1] + OBSERVER_FIELDS[2:], READ_BYTES):
                add_residuals(reduced, i, rows)
        return reduced
    plant_bytes, observer_bytes = block_sizes(plant_file, observer_files)
    cursors = {i: Cursor(path, observer_bytes) for i, path in observer_files.items()}
    reference = TaskReference.compile(scenario.task, count)
    reduced.task_errors = Envelope(*span, BINS, 2)
    total = trace_rows(plant_file)
    stride = max(1, math.ceil(total / PATH_POINTS))
    path_t: list[np.ndarray] = []
    path_points: list[np.ndarray] = []
    offset = 0
    for block, last in with_last(iter_trace(plant_file, PLANT_FIELDS, plant_bytes)):
        t, points = block["t"], block["points"]
        sigma = task_jacobian(points)
        sigma_d = reference.sigma_at(t)
        centroid_error = np.linalg.norm(sigma_d[:, 0] - sigma[:, 0], axis=1)
        formation_error = np.linalg.norm((sigma_d[:, 1:] - sigma[:, 1:]).reshape(len(t), -1), axis=1)
        reduced.task_errors.add(t, np.column_stack([centroid_error, formation_error]))
        index = np.arange(offset, offset + len(t))
        keep = (index % stride == 0) | (index == total - 1)
        path_t.append(t[keep])
        path_points.append(points[keep])
        offset += len(t)
        for i, cursor in cursors.items():
            taken = cursor.take_until(math.inf if last else float(t[-1]))
            if taken is None:
                continue
            at = np.clip(np.searchsorted(t, taken["t"] - ALIGN_S), 0, len(t) - 1)
            error = np.linalg.norm((taken["x_hat"] - points[at]).reshape(len(at), -1), axis=1)
            reduced.observers[i].error.add(taken["t"], error)
            add_residuals(reduced, i, taken)
    for cursor in cursors.values():
        cursor.close()
    reduced.path_t, reduced.path_points = np.concatenate(path_t), np.concatenate(path_points)
    return reduced


def add_residuals(reduced: Reduced, i: int, rows: Batch) -> None:
    columns = np.asarray(reduced.monitored) - 1
    residual, threshold = rows["residual"][:, columns], rows["threshold"][:, columns]
    series = reduced.observers[i]
    if reduced.overlaid:
        series.residuals.add(rows["t"], residual / np.maximum(threshold, 1e-12))
        return
    paired = np.stack([residual, threshold], axis=2).reshape(len(rows["t"]), -1)
    series.residuals.add(rows["t"], paired)


def block_sizes(plant: Path, observers: dict[int, Path]) -> tuple[int, int]:
    """Bytes per block of the plant and of each observer trace so that what is held at once, the
    plant's block and the estimates of the same span of time, stays near :data:`READ_BYTES`."""
    plant_rows = trace_rows(plant)
    plant_row = field_bytes(plant, PLANT_FIELDS)
    observer_row = {  # B of each observer's rows per plant row
        i: field_bytes(path, OBSERVER_FIELDS) * trace_rows(path) / plant_rows for i, path in observers.items()
    }
    per_plant_row = plant_row + sum(observer_row.values())  # B of everything per plant row
    rows = max(1, int(READ_BYTES // per_plant_row))
    largest = max(observer_row.values(), default=0.0)
    return rows * plant_row, max(1, int(rows * largest))


def field_bytes(path: Path, names: Sequence[str]) -> int:
    """B per row of the named fields of a trace file."""
    first = next(iter_trace(path, names, block_bytes=1))
    return sum(array[0].nbytes for array in first.values())


class Cursor:
    """An observer trace read forward in blocks, handing out rows up to a time."""

    def __init__(self, path: Path, block_bytes: int) -> None:
        self._blocks = iter_trace(path, OBSERVER_FIELDS, block_bytes)
        self._held: Batch | None = None

    def take_until(self, limit: float) -> Batch | None:
        """The rows not handed out yet with ``t - ALIGN_S <= limit`` (None if there are none)."""
        pieces: list[Batch] = []
        while True:
            if self._held is None:
                self._held = next(self._blocks, None)
                if self._held is None:
                    break
            cut = int(np.searchsorted(self._held["t"] - ALIGN_S, limit, side="right"))
            pieces.append({name: array[:cut] for name, array in self._held.items()})
            if cut < len(self._held["t"]):
                self._held = {name: array[cut:] for name, array in self._held.items()}
                break
            self._held = None
        pieces = [piece for piece in pieces if len(piece["t"])]
        if not pieces:
            return None
        return {name: np.concatenate([piece[name] for piece in pieces]) for name in pieces[0]}

    def close(self) -> None:
        self._blocks.close()  # type: ignore[attr-defined]


def with_last(blocks: Iterator[Batch]) -> Iterator[tuple[Batch, bool]]:
    """Each block with whether it is the last one."""
    previous = next(blocks, None)
    for block in blocks:
        yield previous, False  # type: ignore[misc]
        previous = block
    if previous is not None:
        yield previous, True


# --- drawing ----------------------------------------------------------------------------------------


FAULT_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
LEGEND_SIZE = 8


def fault_colour(index: int) -> str:
    return FAULT_COLOURS[index % len(FAULT_COLOURS)]


def paths_figure(reduced: Reduced, path: Path, windows: Sequence[Window] = ()) -> Path:
    """Robot paths, the desired centroid, and a star where each fault starts (on its robot's path)."""
    scenario = reduced.scenario
    if reduced.path_t is None or reduced.path_points is None:
        raise ZenfdiError("expected a plant trace for the paths figure but found none")
    count = scenario.robots.count
    reference = TaskReference.compile(scenario.task, count)
    fig, ax = plt.subplots(figsize=(8.6, 5))
    centroid = reference.sigma_at(reduced.path_t)[:, 0]
    ax.plot(centroid[:, 0], centroid[:, 1], "k--", lw=1, label="desired centroid")
    colours = []
    for i in range(count):
        points = reduced.path_points[:, i]
        (line,) = ax.plot(points[:, 0], points[:, 1], lw=1.2, label=f"robot {i + 1}" if count <= 12 else None)
        colours.append(line.get_color())
        ax.plot(*points[0], "x", color=line.get_color())
        ax.plot(*points[-1], "D", color=line.get_color(), ms=4)
    for window in windows:
        if not 1 <= window.robot <= count or window.start > reduced.path_t[-1]:
            continue
        at = min(int(np.searchsorted(reduced.path_t, window.start)), len(reduced.path_t) - 1)
        x, y = reduced.path_points[at, window.robot - 1]
        ax.plot(x, y, "*", ms=14, mec="k", mew=0.8, color=colours[window.robot - 1], label=window.label(), zorder=5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=LEGEND_SIZE, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(f"{scenario.name}: robot paths (x start, diamond end, star fault onset)", fontsize=10)
    return save(fig, path)


def errors_figure(reduced: Reduced, windows: Sequence[Window], path: Path) -> Path:
    scenario = reduced.scenario
    if reduced.task_errors is None:
        raise ZenfdiError("expected a plant trace for the errors figure but found none")
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.6), sharex=True)
    axes[1].plot(*reduced.task_errors.points(0), color="C0")
    axes[1].set_ylabel("centroid error [m]")
    axes[2].plot(*reduced.task_errors.points(1), color="C0")
    axes[2].set_ylabel("formation error [m]")
    labelled = len(reduced.observers) <= MAX_PANELS
    for i, series in reduced.observers.items():
        axes[0].plot(*series.error.points(0), lw=0.7, alpha=0.7, label=f"observer {i}" if labelled else None)
    total = all_observers_error(reduced)
    if total is not None:
        axes[0].plot(*total, "k", lw=1.4, label="all observers together")
    axes[0].set_ylabel("estimation error [m]")
    axes[0].set_yscale("log")
    axes[2].set_xlabel("t [s]")
    shade_faults(axes, windows, None, scenario.duration)
    lines = [(h, lab) for h, lab in zip(*axes[0].get_legend_handles_labels(), strict=True) if "fault" not in lab]
    if lines:
        axes[0].legend(*zip(*lines, strict=True), fontsize=LEGEND_SIZE, ncol=2, loc="lower left", framealpha=0.85)
    faults = [(h, lab) for h, lab in zip(*axes[1].get_legend_handles_labels(), strict=True) if "fault" in lab]
    if faults:
        axes[1].legend(*zip(*faults, strict=True), fontsize=LEGEND_SIZE, loc="upper left", framealpha=0.85)
    axes[0].set_title(r"$\|\hat x_i - x\|$: each observer's estimate of the whole team against the truth", fontsize=9)
    axes[1].set_title("centroid: distance to the desired centroid", fontsize=9)
    axes[2].set_title("formation: distance to the desired formation (all offsets together)", fontsize=9)
    fig.suptitle(f"{scenario.name}: estimation and task errors (shaded: faults active)", fontsize=10)
    return save(fig, path)


def all_observers_error(reduced: Reduced) -> tuple[np.ndarray, np.ndarray] | None:
    """The team's estimation error sqrt(sum_i ||x_hat_i - x||^2) per bin, drawn from its smallest to
    its largest value (each observer's extremes in the bin), bin after bin."""
    envelopes = [series.error for series in reduced.observers.values()]
    if not envelopes:
        return None
    filled = np.any([e.filled() for e in envelopes], axis=0)
    low = np.sqrt(sum(np.where(e.filled(), e.min_v[:, 0], 0.0) ** 2 for e in envelopes))[filled]
    high = np.sqrt(sum(np.where(e.filled(), e.max_v[:, 0], 0.0) ** 2 for e in envelopes))[filled]
    first = envelopes[0]
    middle = first.start + (np.flatnonzero(filled) + 0.5) * (first.stop - first.start) / first.bins
    return np.repeat(middle, 2), np.column_stack([low, high]).ravel()


SETTLED = 2.0  # a threshold within this factor of its steady value has left the start-up transient
HEADROOM = 1.25  # the y axis goes this much above what it must show
FLAGGED_VIEW = 6.0  # and at most this many steady thresholds high: a fault's residual may leave the top


def decision_limits(t: np.ndarray, residual: np.ndarray, threshold: np.ndarray) -> tuple[float, float]:
    """(settled, top): the time from which the threshold is within :data:`SETTLED` of its steady value
    (its median over the last half of the run), and a y limit that holds the threshold and the residual
    from then on, at most :data:`FLAGGED_VIEW` steady thresholds (so the start-up transient, which may
    be a hundred times larger, does not squash the region where the alarm is decided)."""
    finite = np.isfinite(threshold)
    if not finite.any():
        top = float(np.nanmax(residual)) if np.isfinite(residual).any() else 1.0
        return float(t[0]) if len(t) else 0.0, top * HEADROOM if top > 0 else 1.0
    tf, mu = t[finite], threshold[finite]
    steady = float(np.median(mu[tf >= tf[0] + (tf[-1] - tf[0]) / 2]))
    if not steady > 0:
        steady = float(np.max(mu)) or 1.0
    inside = np.flatnonzero(mu <= SETTLED * steady)
    settled = float(tf[inside[0]]) if len(inside) else float(tf[0])
    later = t >= settled
    seen = max(float(np.max(threshold[later & finite], initial=steady)), float(np.max(residual[later], initial=0.0)))
    return settled, min(seen, FLAGGED_VIEW * steady) * HEADROOM


def residuals_figure(reduced: Reduced, k: int, windows: Sequence[Window], path: Path) -> Path:
    """One panel per observer i: ||Gamma_k r_i|| against mu_ik, y axis scaled to the decision region
    (:func:`decision_limits`), the faults of robot k shaded and each alarm raise on k drawn."""
    scenario, observers = reduced.scenario, reduced.observers
    column = 2 * reduced.monitored.index(k)
    fig, axes = plt.subplots(len(observers), 1, figsize=(7, 1.55 * len(observers) + 1.3), sharex=True, squeeze=False)
    for ax, (i, series) in zip(axes[:, 0], observers.items(), strict=True):
        t, residual = series.residuals.points(column)
        _, threshold = series.residuals.points(column + 1)
        ax.plot(t, residual, lw=0.8, color="C0", label=rf"residual $\|\Gamma_{{{k}}}\, r_i\|$")
        ax.plot(t, threshold, "--", lw=1.0, color="C1", label=rf"threshold $\mu_{{i{k}}}$")
        if len(t):
            _, top = decision_limits(t, residual, threshold)
            ax.set_ylim(0, top)
        for n, raised in enumerate(reduced.raises.get((i, k), [])):
            ax.axvline(raised, color="k", lw=0.8, ls=":", label="alarm raised" if n == 0 else None)
            if n == 0:
                ax.annotate(
                    f"{raised:.2f} s",
                    (raised, 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(3, -10),
                    textcoords="offset points",
                    fontsize=7,
                )
        ax.set_ylabel(f"observer {i}\n[m]", fontsize=8)
    shade_faults(axes[:, 0], windows, k, scenario.duration)
    handles: dict[str, Any] = {}
    for ax in axes[:, 0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(
        list(handles.values()),
        list(handles),
        fontsize=LEGEND_SIZE,
        ncol=2,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.965),
        frameon=False,
    )
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(
        f"{scenario.name}: residual on robot {k} at each observer i ({scenario.thresholds.mode} threshold)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / fig.get_figheight()))
    return save(fig, path, layout=False)


def overlaid_residuals_figure(reduced: Reduced, k: int, windows: Sequence[Window], path: Path) -> Path:
    """Large teams: residual / threshold of every observer, overlaid (above 1 means flagged)."""
    scenario, observers = reduced.scenario, reduced.observers
    column = reduced.monitored.index(k)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for n, series in enumerate(observers.values()):
        ax.plot(*series.residuals.points(column), lw=0.5, alpha=0.6, label="one line per observer" if n == 0 else None)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="threshold (ratio 1)")
    first = [times[0] for (_, target), times in reduced.raises.items() if target == k and times]
    if first:
        ax.axvline(min(first), color="k", lw=0.8, ls=":", label=f"first alarm raised ({min(first):.2f} s)")
    ax.set_ylabel(rf"$\|\Gamma_{{{k}}}\, r_i\| \;/\; \mu_{{i{k}}}$")
    ax.set_xlabel("t [s]")
    ax.set_yscale("log")
    shade_faults([ax], windows, k, scenario.duration)
    ax.legend(fontsize=LEGEND_SIZE, loc="upper right", framealpha=0.85)
    ax.set_title(f"{scenario.name}: residual on robot {k} over threshold, all {len(observers)} observers", fontsize=10)
    return save(fig, path)


def shade_faults(axes: Any, windows: Sequence[Window], robot: int | None, duration: float) -> None:
    """Shade fault windows (all faults, or those of ``robot``), one colour per fault, labelled, without
    widening the time axis."""
    for index, window in enumerate(windows):
        if robot is not None and window.robot != robot:
            continue
        end = window.end if window.end is not None else duration
        for ax in np.ravel(axes):
            ax.axvspan(window.start, end, color=fault_colour(index), alpha=0.12, lw=0, label=window.label())
    for ax in np.ravel(axes):
        ax.set_xlim(0, duration)


def save(fig: Any, path: Path, layout: bool = True) -> Path:
    if layout:
        fig.tight_layout()
    # tight_layout leaves a placeholder layout engine behind, for which savefig makes a pass over the
    # whole figure (a draw with drawing disabled) before the real one; with none the file is the same,
    # byte for byte. None means none only while the rc asks for no automatic layout.
    with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
