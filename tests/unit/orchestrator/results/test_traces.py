"""Traces written in chunks: the final file is the one-shot merge of every batch, whatever the chunking;
memory held is bounded; a run that never finished leaves chunks that read as the trace so far."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from zenfdi.orchestrator.results.traces import TraceWriter, load_trace, merge_batches

ROW_BYTES = 8 * (1 + 3)  # t and a 3-vector per row


def batch(start: float, rows: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = start + 0.1 * np.arange(rows)
    return {"t": t, "residual": rng.normal(size=(rows, 3))}


@settings(max_examples=30, deadline=None)
@given(
    starts=st.lists(st.integers(0, 50), min_size=1, max_size=20),  # out of order, with equal times
    rows=st.integers(1, 6),
    spool_rows=st.integers(1, 40),
)
def test_the_final_trace_is_the_merge_of_every_batch_whatever_the_chunks(tmp_path_factory, starts, rows, spool_rows):
    folder = tmp_path_factory.mktemp("trace")
    rng = np.random.default_rng(0)
    batches = [batch(float(s), rows, rng) for s in starts]
    writer = TraceWriter(folder / "observer-1.npz", spool_bytes=spool_rows * ROW_BYTES)
    for b in batches:
        writer.append(b)
        assert writer.waiting_bytes < writer.spool_bytes  # what waits in memory never reaches the budget
    writer.finish()
    expected = merge_batches(batches)
    with np.load(folder / "observer-1.npz") as final:
        assert set(final.files) == {"t", "residual"}
        for name in expected:
            np.testing.assert_array_equal(final[name], expected[name])
    assert not writer.part.exists() and writer.rows == len(starts) * rows
    assert writer.last_t == expected["t"].max()


def test_a_trace_that_was_never_finished_reads_from_its_chunks(tmp_path):
    rng = np.random.default_rng(1)
    writer = TraceWriter(tmp_path / "plant.npz", spool_bytes=10**9)
    batches = [batch(5.0, 4, rng), batch(0.0, 4, rng)]
    for b in batches:
        writer.append(b)
        writer.spool()  # as the emulator's 10 s checkpoint does
    writer.append(batch(9.0, 2, rng))  # still in memory when the process dies: lost, as it must be
    assert not (tmp_path / "plant.npz").exists()
    trace = load_trace(tmp_path / "plant.npz")
    np.testing.assert_array_equal(trace["t"], merge_batches(batches)["t"])
    writer.finish()
    assert load_trace(tmp_path / "plant.npz")["t"].shape == (10,)


def test_a_trace_that_received_nothing_writes_nothing(tmp_path):
    writer = TraceWriter(tmp_path / "observer-2.npz")
    writer.finish()
    assert list(tmp_path.iterdir()) == []


def test_chunks_in_time_order_are_streamed_into_the_same_file_numpy_reads(tmp_path):
    rng = np.random.default_rng(2)
    batches = [batch(float(k), 3, rng) for k in range(0, 60, 3)]  # in order, as one publisher sends them
    writer = TraceWriter(tmp_path / "observer-3.npz", spool_bytes=5 * ROW_BYTES)
    for b in batches:
        writer.append(b)
    assert len(list(writer.part.glob("*.npz"))) > 5
    writer.finish()
    expected = merge_batches(batches)
    with np.load(tmp_path / "observer-3.npz") as final:
        assert final["residual"].shape == (60, 3)
        for name in expected:
            np.testing.assert_array_equal(final[name], expected[name])
