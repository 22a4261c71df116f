"""Per-message figures in constant memory: the tallied sketch is the sketch of every value added one by one."""

from __future__ import annotations

import numpy as np
from ddsketch import DDSketch

from zenfdi.stats import Quantiles


def test_tallied_quantiles_are_those_of_the_sketch_fed_value_by_value():
    rng = np.random.default_rng(4)
    streams = {
        "ages on a tick grid with rounding": (0.02 + rng.integers(0, 5, 50_000) * 0.02)
        * (1 + 1e-16 * rng.normal(size=50_000)),
        "latencies": rng.exponential(0.003, 50_000),
        "with zeros and negatives": np.concatenate(
            [np.zeros(300), -rng.exponential(0.01, 700), rng.normal(0, 1, 9000)]
        ),
        "many bins": np.exp(rng.uniform(-30, 30, 20_000)),  # more bins than are tallied before a flush
    }
    for name, values in streams.items():
        tallied, direct = Quantiles(), DDSketch(relative_accuracy=Quantiles.RELATIVE_ACCURACY)
        for value in values.tolist():
            tallied.add(value)
            direct.add(value)
        summary = tallied.summary()
        assert summary.count == len(values) and summary.max == float(values.max()), name
        for quantile, got in ((0.5, summary.p50), (0.99, summary.p99)):
            assert got == min(direct.get_quantile_value(quantile), float(values.max())), (name, quantile)
