"""Series reduced, as they stream past, to what a figure can show: memory fixed by the figure, not the run.

- :class:`Envelope` keeps, for every time bin of a plot and every column, the first, last, smallest and
  largest sample (with their times). Drawn as a line through those four points per bin, in time order,
  a series looks as the whole series would at any bin narrower than a pixel column (the "M4"
  reduction of Jugel et al., VLDB 2014): every column of pixels the full line touches lies between
  the extremes of the samples that fall in it, and the line enters and leaves the column where the
  first and last sample are.
- :class:`LogQuantiles` counts samples in logarithmic buckets, for quantiles within a fixed relative
  error (axis limits).

Samples may arrive in any order and in blocks of any size: the result is the same.
"""

from __future__ import annotations

import math

import numpy as np


class Envelope:
    """``columns`` series over the time span [start, stop) s, reduced to ``bins`` bins of equal width.

    :meth:`add` takes times (R,) s and values (R, C); :meth:`points` gives, per column, the reduced line
    as times and values (4 x bins-with-samples,), in time order. Samples outside the span go to the
    first or last bin."""

    def __init__(self, start: float, stop: float, bins: int, columns: int) -> None:
        if not (math.isfinite(start) and math.isfinite(stop) and stop > start):
            raise ValueError(f"expected a finite span with stop > start but found [{start}, {stop})")
        if bins < 1 or columns < 1:
            raise ValueError(f"expected at least one bin and one column but found {bins} and {columns}")
        self.start, self.stop, self.bins, self.columns = start, stop, bins, columns
        self.first_t = np.full(bins, np.inf)
        self.last_t = np.full(bins, -np.inf)
        self.first_v = np.zeros((bins, columns))
        self.last_v = np.zeros((bins, columns))
        self.min_v = np.full((bins, columns), np.inf)
        self.max_v = np.full((bins, columns), -np.inf)
        self.min_t = np.zeros((bins, columns))
        self.max_t = np.zeros((bins, columns))

    def bin_of(self, t: np.ndarray) -> np.ndarray:
        scaled = (np.asarray(t, float) - self.start) * (self.bins / (self.stop - self.start))
        return np.clip(np.floor(scaled), 0, self.bins - 1).astype(np.intp)

    def add(self, t: np.ndarray, values: np.ndarray) -> None:
        t = np.asarray(t, float)
        values = np.asarray(values, float).reshape(len(t), self.columns)
        if not len(t):
            return
        bins = self.bin_of(t)
        order = np.argsort(bins, kind="stable")
        t, values, bins = t[order], values[order], bins[order]
        starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
        touched = bins[starts]
        segment = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(t)]))
        rows = np.arange(len(t))

        def first_row_where(mask: np.ndarray) -> np.ndarray:
            """Per segment (and column), the first row where ``mask`` holds (masks here always hold once)."""
            marked = np.where(mask, rows if mask.ndim == 1 else rows[:, None], len(t))
            return np.minimum(np.minimum.reduceat(marked, starts, axis=0), len(t) - 1)

        t_first, t_last = np.minimum.reduceat(t, starts), np.maximum.reduceat(t, starts)
        first = values[first_row_where(t == t_first[segment])]
        last = values[first_row_where(t == t_last[segment])]
        earlier = t_first < self.first_t[touched]
        self.first_v[touched] = np.where(earlier[:, None], first, self.first_v[touched])
        self.first_t[touched] = np.where(earlier, t_first, self.first_t[touched])
        later = t_last > self.last_t[touched]
        self.last_v[touched] = np.where(later[:, None], last, self.last_v[touched])
        self.last_t[touched] = np.where(later, t_last, self.last_t[touched])
        for reduce, best, at, better in (
            (np.fmin, self.min_v, self.min_t, np.less),
            (np.fmax, self.max_v, self.max_t, np.greater),
        ):
            extreme = reduce.reduceat(values, starts, axis=0)
            where = first_row_where(values == extreme[segment])
            replace = better(extreme, best[touched])
            best[touched] = np.where(replace, extreme, best[touched])
            at[touched] = np.where(replace, t[where], at[touched])

    def filled(self) -> np.ndarray:
        """The bins that received a sample, (B,) bool."""
        return np.isfinite(self.first_t)

    def points(self, column: int) -> tuple[np.ndarray, np.ndarray]:
        """The reduced line of one column: times (s) and values, four per filled bin, in time order."""
        keep = self.filled()
        t = np.column_stack([self.first_t[keep], self.min_t[keep, column], self.max_t[keep, column], self.last_t[keep]])
        v = np.column_stack(
            [self.first_v[keep, column], self.min_v[keep, column], self.max_v[keep, column], self.last_v[keep, column]]
        )
        order = np.argsort(t, axis=1, kind="stable")
        return np.take_along_axis(t, order, axis=1).ravel(), np.take_along_axis(v, order, axis=1).ravel()


class LogQuantiles:
    """Quantiles of ``columns`` series of non-negative values, within ``accuracy`` relative error.

    Values in [LOW, HIGH) fall in buckets growing by a factor (1 + 2 accuracy); smaller values (zero
    included) count in one bucket read as 0, larger ones in one read as HIGH. NaN is not counted."""

    LOW, HIGH = 1e-12, 1e12

    def __init__(self, columns: int, accuracy: float = 0.01) -> None:
        self.columns = columns
        self.log_growth = math.log1p(2 * accuracy)
        self.buckets = math.ceil(math.log(self.HIGH / self.LOW) / self.log_growth) + 2
        self.counts = np.zeros((columns, self.buckets), np.int64)

    def add(self, values: np.ndarray) -> None:
        values = np.asarray(values, float).reshape(-1, self.columns)
        counted = ~np.isnan(values)
        with np.errstate(divide="ignore", invalid="ignore"):
            index = np.floor(np.log(np.maximum(values, 0.0) / self.LOW) / self.log_growth) + 1
        index = np.clip(np.nan_to_num(index, nan=0.0, neginf=0.0, posinf=self.buckets - 1), 0, self.buckets - 1)
        flat = (index.astype(np.int64) + self.buckets * np.arange(self.columns))[counted]
        self.counts += np.bincount(flat, minlength=self.columns * self.buckets).reshape(self.columns, self.buckets)

    def quantile(self, q: float) -> np.ndarray:
        """(C,) the q-quantile of each column (NaN for a column with no value)."""
        cumulative = np.cumsum(self.counts, axis=1)
        total = cumulative[:, -1]
        bucket = np.array(
            [np.searchsorted(row, max(1, math.ceil(q * n))) for row, n in zip(cumulative, total, strict=True)]
        )
        middle = self.LOW * np.exp((bucket - 0.5) * self.log_growth)
        value = np.where(bucket == 0, 0.0, np.where(bucket == self.buckets - 1, self.HIGH, middle))
        return np.where(total > 0, value, np.nan)
