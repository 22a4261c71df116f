"""Traces written as they come, in memory that does not grow with the length of a run.

A trace (``traces/observer-<i>.npz``, ``traces/plant.npz``) receives telemetry batches: dicts of arrays
sharing a leading time axis, with a ``t`` array (s). Batches are held in memory only until about
:data:`SPOOL_BYTES` of them are waiting, or until :meth:`TraceWriter.spool` is called (the emulator
does so every 10 s); then they go to a numbered chunk, ``traces/<name>.part/<n>.npz``. A crashed run
leaves its chunks, which :func:`load_trace` reads as one trace. On :meth:`TraceWriter.finish` the
chunks become the final ``traces/<name>.npz``, sorted by time, and the chunk folder is removed. Chunks
in time order (the usual case) are copied into the file one at a time, so even then the memory held
is one chunk's; batches out of order are merged in memory. :func:`iter_trace` reads a final file back
in blocks of rows, so that what reads it (the figures) holds a block, not the trace.
"""

from __future__ import annotations

import shutil
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from zenfdi.errors import ZenfdiError

Batch = dict[str, np.ndarray]

SPOOL_BYTES = 8 * 2**20  # B of batches a trace holds in memory before they go to a chunk on disk (default)
BLOCK_BYTES = 4 * 2**20  # B of rows :func:`iter_trace` reads at a time (default)
PART_SUFFIX = ".part"


def save_npz(path: Path, arrays: Batch) -> None:
    """Write atomically, so that a crash mid-write leaves no half file under ``path``."""
    temporary = path.with_name(path.name.removesuffix(".npz") + ".tmp.npz")
    np.savez(temporary, **arrays)  # type: ignore[arg-type]
    temporary.replace(path)


def merge_batches(batches: Sequence[Batch]) -> Batch:
    """Concatenate telemetry batches and sort them by time (stable: equal times keep arrival order)."""
    merged = {name: np.concatenate([b[name] for b in batches]) for name in batches[0]}
    order = np.argsort(merged["t"], kind="stable")
    return {name: array[order] for name, array in merged.items()}


def _chunks(part: Path) -> list[Path]:
    return sorted(part.glob("*.npz"), key=lambda p: int(p.stem)) if part.is_dir() else []


def _read_chunks(part: Path) -> list[Batch]:
    return _read_chunks_of(_chunks(part))


class TraceWriter:
    """One trace: batches appended in arrival order, spooled to chunks, assembled at the end."""

    def __init__(self, path: Path, spool_bytes: int = SPOOL_BYTES) -> None:
        self.path = path
        self.part = path.with_name(path.name.removesuffix(".npz") + PART_SUFFIX)
        self.spool_bytes = spool_bytes
        self._waiting: list[Batch] = []
        self.waiting_bytes = 0  # B of batches held in memory now
        self._chunks = 0
        self.rows = 0  # rows appended so far
        self.last_t = float("-inf")  # s: the latest time appended so far

    def append(self, batch: Batch) -> None:
        self._waiting.append(batch)
        self.waiting_bytes += sum(array.nbytes for array in batch.values())
        self.rows += len(batch["t"])
        if len(batch["t"]):
            self.last_t = max(self.last_t, float(np.max(batch["t"])))
        if self.waiting_bytes >= self.spool_bytes:
            self.spool()

    def spool(self) -> None:
        """The batches waiting in memory, as one more chunk on disk."""
        if not self._waiting:
            return
        self.part.mkdir(parents=True, exist_ok=True)
        merged = {name: np.concatenate([b[name] for b in self._waiting]) for name in self._waiting[0]}
        save_npz(self.part / f"{self._chunks}.npz", merged)
        self._chunks += 1
        self._waiting, self.waiting_bytes = [], 0

    def finish(self) -> None:
        """The final trace file (nothing is written for a trace that received nothing)."""
        pieces: list[Path | Batch] = [*_chunks(self.part), *self._waiting]
        if pieces:
            write_trace(self.path, pieces)
        shutil.rmtree(self.part, ignore_errors=True)
        self._waiting, self.waiting_bytes = [], 0


def _field(piece: Path | Batch, name: str) -> np.ndarray:
    if isinstance(piece, Path):
        with np.load(piece) as arrays:
            return arrays[name]
    return piece[name]


def write_trace(path: Path, pieces: Sequence[Path | Batch]) -> None:
    """The pieces (chunk files or batches, in arrival order) as one ``.npz`` sorted by time.

    Pieces already in time order are copied into the file one at a time, so the memory this takes is
    one piece's, however long the trace; only pieces out of order are merged in memory."""
    times = [_field(piece, "t") for piece in pieces]
    t = np.concatenate(times)
    if len(t) > 1 and np.any(np.diff(t) < 0):
        batches = [piece if isinstance(piece, dict) else _read_chunks_of([piece])[0] for piece in pieces]
        save_npz(path, merge_batches(batches))
        return
    first = pieces[0]
    names = list(first) if isinstance(first, dict) else _names(first)
    temporary = path.with_name(path.name.removesuffix(".npz") + ".tmp.npz")
    with zipfile.ZipFile(temporary, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name in names:
            head = _field(first, name)
            header = np.lib.format.header_data_from_array_1_0(head)
            header["shape"] = (len(t), *head.shape[1:])
            header["fortran_order"] = False
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_2_0(member, header)
                for piece in pieces:
                    member.write(np.ascontiguousarray(_field(piece, name), dtype=head.dtype).tobytes())
    temporary.replace(path)


def _names(chunk: Path) -> list[str]:
    with np.load(chunk) as arrays:
        return list(arrays.files)


def _read_chunks_of(chunks: Sequence[Path]) -> list[Batch]:
    batches = []
    for chunk in chunks:
        with np.load(chunk) as arrays:
            batches.append({name: arrays[name] for name in arrays.files})
    return batches


def load_trace(path: Path) -> Batch:
    """A trace as one dict of arrays sorted by time: the final file, or else the chunks a run that
    did not finish left beside it. Raises ``FileNotFoundError`` when there is neither."""
    path = Path(path)
    if path.is_file():
        with np.load(path) as arrays:
            return {name: arrays[name] for name in arrays.files}
    batches = _read_chunks(path.with_name(path.name.removesuffix(".npz") + PART_SUFFIX))
    if not batches:
        raise FileNotFoundError(f"{path}: no trace, and no chunks of one beside it")
    return merge_batches(batches)


def trace_rows(path: Path) -> int:
    """Rows in a final trace file, from the header of its time array alone."""
    with zipfile.ZipFile(path) as archive, archive.open("t.npy") as member:
        shape, _, _ = _read_header(member)
    return shape[0]


def _read_header(member: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(member)
    return np.lib.format.read_array_header_2_0(member)


def iter_trace(path: Path, names: Sequence[str], block_bytes: int = BLOCK_BYTES) -> Iterator[Batch]:
    """The fields ``names`` of a final trace file, in file (time) order, as batches of about
    ``block_bytes`` each: memory held is one batch's however long the trace. Raises ``ZenfdiError``
    when a field is missing or the rows of two fields do not match."""
    path = Path(path)
    with zipfile.ZipFile(path) as archive:
        members, shapes, dtypes = {}, {}, {}
        try:
            for name in names:
                if f"{name}.npy" not in archive.namelist():
                    raise ZenfdiError(f"{path}: expected a field {name!r} but found {sorted(archive.namelist())}")
                member = members[name] = archive.open(f"{name}.npy")
                shapes[name], fortran, dtypes[name] = _read_header(member)
                if fortran and len(shapes[name]) > 1:
                    raise ZenfdiError(f"{path}: expected {name!r} in C order but found Fortran order")
            rows = {shape[0] for shape in shapes.values()}
            if len(rows) != 1:
                raise ZenfdiError(f"{path}: expected one row count for {list(names)} but found {shapes}")
            total = rows.pop()
            row_bytes = {name: int(np.prod(shapes[name][1:], dtype=np.int64)) * dtypes[name].itemsize for name in names}
            per_block = max(1, block_bytes // max(1, sum(row_bytes.values())))
            for start in range(0, total, per_block):
                count = min(per_block, total - start)
                yield {
                    name: np.frombuffer(
                        _read_exactly(members[name], count * row_bytes[name], path), dtypes[name]
                    ).reshape((count, *shapes[name][1:]))
                    for name in names
                }
        finally:
            for member in members.values():
                member.close()


def _read_exactly(member: IO[bytes], size: int, path: Path) -> bytes:
    data = member.read(size)
    if len(data) != size:
        raise ZenfdiError(f"{path}: expected {size} more bytes of a field but found {len(data)} (a truncated file)")
    return data
