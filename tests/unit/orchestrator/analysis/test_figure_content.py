"""Every figure readable on its own: titles, axis names with units, legends a person can read, the
faults and alarms drawn, data in view, and limits that hold the region where an alarm is decided
(not the start-up transient). The figures are caught before they are saved and looked at."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from tests.conftest import scenario_variant
from zenfdi.orchestrator.analysis import figures
from zenfdi.orchestrator.analysis.margins import MarginPoint
from zenfdi.orchestrator.campaign import report
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.orchestrator.results.summary import read_summary

READABLE_PT = 7.0


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper simulation, 40 s (both faults active), noise as in the paper."""
    out = tmp_path_factory.mktemp("figures")
    simulate(scenario_variant(duration=40.0), out, figures=False)
    return out


@pytest.fixture
def caught(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The figures as drawn, by file name, before saving (saving still happens)."""
    held: dict[str, Any] = {}
    save = figures.save

    def catching(fig: Any, path: Path, layout: bool = True) -> Path:
        fig.canvas.draw()
        held[Path(path).name] = {"fig": fig, "axes": list(fig.axes), "texts": texts_of(fig)}
        return save(fig, path, layout)

    monkeypatch.setattr(figures, "save", catching)
    return held


def texts_of(fig: Any) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel(), *(t.get_text() for t in ax.texts)]
        legend = ax.get_legend()
        if legend is not None:
            out += [t.get_text() for t in legend.get_texts()]
    for legend in fig.legends:
        out += [t.get_text() for t in legend.get_texts()]
    return [t for t in out if t]


def legend_texts(fig: Any) -> list[Any]:
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    return [t for legend in legends for t in legend.get_texts()]


def inked(path: Path) -> float:
    image = plt.imread(path)[..., :3]
    return float((image.mean(axis=2) < 0.9).mean())


def test_errors_figure_has_a_title_a_legend_per_observer_and_explained_fault_shading(run, caught):
    figures.render_figures(run, workers=1)
    errors = caught["errors.png"]
    assert errors["fig"]._suptitle is not None and "errors" in errors["fig"]._suptitle.get_text()
    labels = [t.get_text() for t in legend_texts(errors["fig"])]
    assert {f"observer {i}" for i in range(1, 6)} <= set(labels)
    summary = read_summary(run / "summary.json")
    for fault in summary.faults:  # each shade is named: robot, kind, onset
        assert any(f"robot {fault.robot} {fault.kind}" in label and f"{fault.start:g}" in label for label in labels)
    assert all(t.get_fontsize() >= READABLE_PT for t in legend_texts(errors["fig"]))
    for ax in errors["axes"]:
        assert ax.get_title() and ax.get_ylabel().endswith("[m]")
    assert inked(run / "figures" / "errors.png") > 0.02


def test_residual_figures_show_the_decision_region_the_alarms_and_readable_legends(run, caught):
    figures.render_figures(run, workers=1)
    summary = read_summary(run / "summary.json")
    for fault in summary.faults:
        drawn = caught[f"residuals-robot-{fault.robot}.png"]
        fig = drawn["fig"]
        assert fig._suptitle is not None and f"robot {fault.robot}" in fig._suptitle.get_text()
        assert all(t.get_fontsize() >= READABLE_PT for t in legend_texts(fig))
        labels = [t.get_text() for t in legend_texts(fig)]
        assert "alarm raised" in labels and any("fault" in label for label in labels)
        for ax, (observer, t_alarm) in zip(drawn["axes"], sorted(fault.detected_by.items()), strict=True):
            residual, threshold = ax.get_lines()[:2]
            t, mu = threshold.get_data()
            steady = float(np.median(np.asarray(mu)[np.asarray(t) > 20.0]))
            low, high = ax.get_ylim()
            # the threshold sits in the lower part of the panel: not squashed under a transient 100x larger
            assert low == 0.0 and steady < high < figures.FLAGGED_VIEW * figures.HEADROOM * steady + 1e-12
            assert high > 1.2 * steady
            assert np.asarray(residual.get_data()[1]).size > 100 and np.asarray(mu).max() > high  # transient cut
            # the first alarm of this observer during the fault is drawn where the summary says
            marks = [line.get_xdata()[0] for line in ax.get_lines()[2:] if line.get_linestyle() == ":"]
            assert t_alarm is not None and any(abs(m - t_alarm) < 1e-9 for m in marks), (observer, marks)
            assert ax.get_ylabel().startswith(f"observer {observer}")


def test_decision_limits_hold_the_threshold_and_the_flagged_residual_but_not_the_transient():
    t = np.linspace(0.0, 60.0, 3001)
    threshold = 0.05 + 5.0 * np.exp(-t)  # a transient 100x the steady value
    residual = np.where(t > 20, 0.2, 0.01) + 3.0 * np.exp(-2 * t)
    settled, top = figures.decision_limits(t, residual, threshold)
    assert 3.0 < settled < 6.0
    assert 0.2 < top < 0.3  # holds the flagged residual 0.2 and the threshold 0.05; not the 5 m transient
    quiet = np.full_like(t, 0.01)
    assert 0.05 < figures.decision_limits(t, quiet, threshold)[1] <= 0.05 * figures.SETTLED * figures.HEADROOM + 1e-9


def test_paths_figure_marks_where_each_fault_starts(run, caught):
    figures.render_figures(run, workers=1)
    drawn = caught["paths.png"]
    ax = drawn["axes"][0]
    assert ax.get_title() and ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    stars = [line for line in ax.get_lines() if line.get_marker() == "*"]
    summary = read_summary(run / "summary.json")
    assert len(stars) == len(summary.faults)
    paths = {line.get_label(): line for line in ax.get_lines() if line.get_label().startswith("robot ")}
    for star, fault in zip(stars, summary.faults, strict=True):
        assert f"robot {fault.robot} {fault.kind}" in star.get_label()
        x, y = star.get_xdata()[0], star.get_ydata()[0]
        path_x, path_y = paths[f"robot {fault.robot}"].get_data()
        assert np.min(np.hypot(np.asarray(path_x) - x, np.asarray(path_y) - y)) < 1e-9  # on its robot's path


# --- campaign figures ----------------------------------------------------------------------------


def rows(false_alarms: float = 0.0) -> list[dict[str, Any]]:
    out = []
    for delay in (0.0, 0.05, 0.2):
        for loss in (0.0, 0.1, 0.3):
            for seed in (0, 1):
                point = f"p-delay={delay}_loss={loss}"
                common = {"point": point, "seed": seed, "network.default.delay": delay, "network.default.loss": loss}
                for robot, kind, base in ((3, "additive", 0.9), (2, "stop", 5.8)):
                    out.append(
                        {
                            **common,
                            "threshold": "exact",
                            "age_proven": delay < 0.2,
                            "false_alarm_rate_per_robot_hour": false_alarms,
                            "fault_robot": robot,
                            "fault_kind": kind,
                            "detected_by_all": True,
                            "delay_median_s": base + delay,  # loss changes nothing: the lines coincide
                        }
                    )
    return out


def drawn(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    held: dict[str, Any] = {}
    real = plt.Figure.savefig

    def catching(fig: Any, path: Any, *args: Any, **kwargs: Any) -> None:
        fig.canvas.draw()
        held[Path(path).name] = {"fig": fig, "texts": texts_of(fig)}
        real(fig, path, *args, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", catching)
    return held


def test_a_campaign_without_false_alarms_says_so_instead_of_an_empty_axis(tmp_path, monkeypatch):
    held = drawn(monkeypatch)
    report.false_alarm_figure(rows(0.0), tmp_path / "false-alarms.png")
    figure = held["false-alarms.png"]
    assert any("no false alarm in any of the 18 runs" in text for text in figure["texts"])
    ax = figure["fig"].axes[0]
    assert ax.get_xlim() == (0.0, 1.0) and ax.get_xlabel() == "false alarms per robot-hour" and ax.get_title()
    report.false_alarm_figure(rows(2.5), tmp_path / "false-alarms.png")
    bars = held["false-alarms.png"]["fig"].axes[0].patches
    assert len(bars) == 9 and all(bar.get_width() == 2.5 for bar in bars)


def test_campaign_detection_figures_name_axes_with_units_and_keep_coinciding_lines_apart(tmp_path, monkeypatch):
    held = drawn(monkeypatch)
    report.detection_figure(rows(), "network.default.delay", "network.default.loss", "exact", tmp_path / "d.png")
    fig = held["d.png"]["fig"]
    for ax in fig.axes:
        assert ax.get_xlabel() == "delay on every link [s]" and "." not in ax.get_ylabel() and ax.get_title()
        lines = ax.get_lines()
        assert len(lines) == 3  # one per loss
        assert len({(line.get_marker(), line.get_linestyle()) for line in lines}) == 3
        # equal values are drawn apart along x, so no line hides another
        xs = [tuple(np.round(line.get_xdata(), 9)) for line in lines]
        assert len(set(xs)) == 3
        assert {t.get_text() for t in ax.get_legend().get_texts()} == {"loss 0", "loss 0.1", "loss 0.3"}
    rate_axes = fig.axes[0]
    assert rate_axes.get_ylim() == (-0.05, 1.05)


def test_the_margin_sweep_fills_its_figure_and_the_unproven_fallback_is_marked(tmp_path, monkeypatch):
    held = drawn(monkeypatch)
    sweeps = {
        mode: [MarginPoint(m, 50 / m**3 * (mode != "fixed-lag"), 1, min(1.0, 1.5 / m), 1.0) for m in (0.5, 1, 2)]
        for mode in ("instant", "age", "fixed-lag")
    }
    report.margin_figure(sweeps, tmp_path / "margin-sweep.png")
    fig = held["margin-sweep.png"]["fig"]
    for ax in fig.axes:  # the panels fill the figure: no third of it left blank for a legend
        box = ax.get_position()
        assert box.y0 < 0.2 and box.y1 > 0.75, box
        assert ax.get_title() and ax.get_xlabel() and ax.get_ylabel()
    assert fig.axes[0].get_ylim()[0] == 0.0  # a rate is never negative
    assert {t.get_text() for t in fig.axes[1].get_legend().get_texts()} == set(sweeps)

    inflation = {
        "age": {0.0: (1, 1, 1), 0.1: (2.6, 7.9, 10.6), 0.48: (1, 1, 1)},
        "lag": {0.0: (1, 1, 1), 0.48: (1, 1, 1)},
    }
    report.inflation_figure(inflation, "network.default.delay", tmp_path / "inflation.png", {("age", 0.48)})
    fig = held["inflation.png"]["fig"]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "delay on every link [s]"
    circled = [line for line in ax.get_lines() if line.get_markerfacecolor() == "none"]
    assert [(line.get_xdata()[0], line.get_ydata()[0]) for line in circled] == [(0.48, 1.0)]
    assert any("not proven" in text for text in held["inflation.png"]["texts"])
