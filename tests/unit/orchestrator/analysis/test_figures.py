"""Figures from traces read in blocks: the reduction keeps what a figure shows whatever the blocks and the
order, a reduced line draws the pixels the full line draws, and the memory rendering takes does not grow
with the length of the run."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import scenario_variant
from zenfdi.orchestrator.analysis import figures
from zenfdi.orchestrator.analysis.reduce import Envelope, LogQuantiles
from zenfdi.orchestrator.results.traces import iter_trace, save_npz
from zenfdi.scenario import scenario_to_yaml


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(1, 400),
    bins=st.integers(1, 50),
    splits=st.lists(st.integers(0, 400), max_size=6),
    seed=st.integers(0, 2**16),
    shuffled=st.booleans(),
)
def test_the_envelope_keeps_each_bins_first_last_and_extremes_whatever_the_blocks(rows, bins, splits, seed, shuffled):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 10.0, rows))
    values = rng.normal(size=(rows, 3)).round(1)  # ties on purpose
    order = rng.permutation(rows) if shuffled else np.arange(rows)
    envelope = Envelope(0.0, 10.0, bins, 3)
    for piece in np.split(order, sorted(s for s in splits if s < rows)):
        envelope.add(t[piece], values[piece])
    which = envelope.bin_of(t)
    assert set(np.flatnonzero(envelope.filled())) == set(which)
    for b in np.unique(which):
        inside = which == b
        for c in range(3):
            line_t, line_v = envelope.points(c)
            got = line_v[4 * list(np.flatnonzero(envelope.filled())).index(b) :][:4]
            assert got.min() == values[inside, c].min() and got.max() == values[inside, c].max()
            assert got[0] == values[inside, c][np.argmin(t[inside])]  # the line enters at the first sample
            assert got[-1] == values[inside, c][np.argmax(t[inside])]  # and leaves at the last
            assert np.all(np.diff(line_t) >= 0)  # drawn in time order


def test_a_reduced_line_draws_the_pixels_the_whole_line_draws():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 3600.0, 360_000)  # an hour at 100 Hz
    v = np.cumsum(rng.normal(size=t.size)) * 0.01 + 0.3 * rng.normal(size=t.size)
    envelope = Envelope(0.0, 3600.0, figures.BINS, 1)
    envelope.add(t, v[:, None])
    assert envelope.points(0)[0].size <= 4 * figures.BINS < t.size / 40

    def pixels(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        fig, ax = plt.subplots(figsize=(7, 2.5), dpi=110)
        ax.plot(x, y, lw=0.8)
        ax.set_xlim(0, 3600)
        ax.set_ylim(v.min() - 0.1, v.max() + 0.1)
        ax.set_axis_off()
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float) / 255
        plt.close(fig)
        return image.mean(axis=2) < 0.5  # inked

    whole, reduced = pixels(t, v), pixels(*envelope.points(0))
    assert whole.sum() > 10_000
    assert (whole != reduced).sum() / whole.sum() < 0.02


def test_a_saved_figure_is_byte_for_byte_the_figure_matplotlib_saves_after_tight_layout(tmp_path):
    def figure() -> plt.Figure:
        fig, axes = plt.subplots(3, 1, figsize=(7, 5), sharex=True)
        for k, ax in enumerate(axes):
            ax.plot(np.arange(50.0), np.sin(np.arange(50.0) / (k + 2)), label=f"line {k}")
            ax.set_ylabel(f"axis {k} [m]")
            ax.legend(fontsize=6, loc="upper left")
        fig.suptitle("a title")
        return fig

    drawn = figure()
    ours = figures.save(drawn, tmp_path / "ours.png")
    assert drawn.get_layout_engine() is None  # so savefig made no layout pass of its own
    theirs = figure()
    theirs.tight_layout()
    theirs.savefig(tmp_path / "theirs.png", dpi=110)  # which renders the figure twice
    plt.close(theirs)
    assert ours.read_bytes() == (tmp_path / "theirs.png").read_bytes()


def test_quantiles_from_log_buckets_are_within_their_accuracy():
    rng = np.random.default_rng(4)
    values = np.column_stack([rng.lognormal(-3, 2, 50_000), np.r_[np.zeros(1000), rng.uniform(0, 5, 49_000)]])
    sketch = LogQuantiles(2, accuracy=0.01)
    for piece in np.array_split(values, 7):
        sketch.add(piece)
    for q in (0.01, 0.5, 0.995):
        exact = np.quantile(values, q, axis=0, method="inverted_cdf")
        got = sketch.quantile(q)
        assert np.all(np.abs(got - exact) <= 0.0101 * exact + 1e-12), (q, got, exact)
    assert sketch.quantile(0.01)[1] == 0.0  # zeros count as zero


def synthetic_results(folder: Path, duration: float) -> Path:
    """A results folder of the paper's team with traces of ``duration`` s (plant 200 Hz, agents 50 Hz)."""
    scenario = scenario_variant(duration=duration)
    count = scenario.robots.count
    folder.mkdir()
    (folder / "scenario.yaml").write_text(scenario_to_yaml(scenario))
    (folder / "traces").mkdir()
    rng = np.random.default_rng(5)
    t = np.arange(0.0, duration, 1 / 200)
    points = np.cumsum(rng.normal(scale=0.01, size=(t.size, count, 2)), axis=0)
    save_npz(folder / "traces" / "plant.npz", {"t": t, "points": points})
    tick = t[::4]
    for i in range(1, count + 1):
        save_npz(
            folder / "traces" / f"observer-{i}.npz",
            {
                "t": tick,
                "x_hat": points[::4] + rng.normal(scale=0.05, size=(tick.size, count, 2)),
                "residual": np.abs(rng.normal(size=(tick.size, count))),
                "threshold": np.full((tick.size, count), 2.0),
            },
        )
    return folder


def reduction_peak(out: Path) -> tuple[figures.Reduced, int]:
    scenario = scenario_variant(duration=float(np.load(out / "traces" / "plant.npz")["t"][-1]) + 1 / 200)
    tracemalloc.start()
    try:
        reduced = figures.reduce_traces(out / "traces", scenario, figures.fault_windows(out, scenario))
        return reduced, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.timeout(120)
def test_rendering_holds_memory_fixed_by_the_figure_not_the_run(tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "READ_BYTES", 2**20)
    short = synthetic_results(tmp_path / "short", 300.0)
    long = synthetic_results(tmp_path / "long", 1500.0)
    trace_bytes = sum(p.stat().st_size for p in (long / "traces").iterdir())
    reduced, long_peak = reduction_peak(long)
    _, short_peak = reduction_peak(short)
    assert trace_bytes > 80 * 2**20
    assert long_peak < trace_bytes / 5
    assert long_peak < 1.25 * short_peak  # five times the run, about the same memory
    assert reduced.path_points is not None and len(reduced.path_points) <= figures.PATH_POINTS + 1

    # what was reduced block by block is what the whole arrays reduce to
    with np.load(long / "traces" / "observer-2.npz") as trace, np.load(long / "traces" / "plant.npz") as plant:
        whole = Envelope(0.0, reduced.scenario.duration, figures.BINS, 1)
        at = np.clip(np.searchsorted(plant["t"], trace["t"] - figures.ALIGN_S), 0, len(plant["t"]) - 1)
        whole.add(trace["t"], np.linalg.norm((trace["x_hat"] - plant["points"][at]).reshape(len(at), -1), axis=1))
    np.testing.assert_array_equal(whole.points(0)[1], reduced.observers[2].error.points(0)[1])
    written = figures.render_figures(long)
    assert {p.name for p in written} >= {"paths.png", "errors.png", "residuals-robot-1.png"}


def test_blocks_of_a_trace_are_its_rows_in_order(tmp_path):
    rng = np.random.default_rng(6)
    arrays = {"t": np.arange(1000.0), "points": rng.normal(size=(1000, 3, 2))}
    save_npz(tmp_path / "plant.npz", arrays)
    blocks = list(iter_trace(tmp_path / "plant.npz", ["t", "points"], block_bytes=7 * 56))
    assert len(blocks) == 143 and max(len(b["t"]) for b in blocks) == 7
    for name, array in arrays.items():
        np.testing.assert_array_equal(np.concatenate([b[name] for b in blocks]), array)
