"""Per-message figures in constant memory: the tallied sketch is the sketch of every value added one by one."""

from __future__ import annotations

import numpy as np
from ddsketch import DDSketch

from zenfdi.stats import Quantiles


def bin_edges_and_their_neighbours() -> np.ndarray:
    """Values on bin edges of the sketch and one ulp either side: where a logarithm one ulp off
    would file a value under the next key."""
    scale = Quantiles.MAPPING._multiplier  # keys are ceil(log2(v) * scale)
    edges = 2.0 ** (np.arange(-4000, 4000) / scale)
    return np.concatenate([edges, np.nextafter(edges, 0.0), np.nextafter(edges, np.inf)])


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
        "bin edges": bin_edges_and_their_neighbours(),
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


def test_values_are_keyed_as_the_sketch_keys_them_to_the_bit():
    # numpy's logarithm is an ulp off the C library's for some of these (one in 24 000 here)
    values = bin_edges_and_their_neighbours()
    expected = [Quantiles.MAPPING.key(value) for value in values.tolist()]
    assert Quantiles._keys(values).tolist() == expected
