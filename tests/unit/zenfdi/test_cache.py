"""The host's content-addressed cache (zenfdi.cache): keyed by every input, safe under concurrent
writers, corrupted entries recomputed, and off when asked."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zenfdi.cache import cached


@pytest.fixture
def folder(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("ZENFDI_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("ZENFDI_CACHE", raising=False)
    return tmp_path / "cache"


def counting(calls: list[int], value: float):
    def compute() -> dict[str, np.ndarray]:
        calls.append(1)
        return {"x": np.full(3, value)}

    return compute


def test_an_entry_is_computed_once_and_keyed_by_every_input(folder):
    calls: list[int] = []
    inputs = {"a": np.eye(2), "k_o": 2.0, "observers": [0, 1]}
    first = cached("t", inputs, counting(calls, 1.0))
    again = cached("t", {"a": np.eye(2), "k_o": 2.0, "observers": [0, 1]}, counting(calls, 9.0))
    assert len(calls) == 1 and np.array_equal(first["x"], again["x"])
    for changed in ({**inputs, "k_o": 2.0 + 1e-15}, {**inputs, "a": np.eye(2) * 2}, {**inputs, "observers": [1]}):
        cached("t", changed, counting(calls, 2.0))
    assert len(calls) == 4
    assert len(list(folder.glob("t-*.npz"))) == 4 and not list(folder.glob(".*"))  # nothing left aside


def test_a_corrupted_or_foreign_entry_is_ignored_and_replaced(folder):
    calls: list[int] = []
    cached("t", {"n": 1}, counting(calls, 1.0))
    (entry,) = folder.glob("t-*.npz")
    entry.write_bytes(b"not a zip file at all")
    assert cached("t", {"n": 1}, counting(calls, 3.0))["x"][0] == 3.0
    other = cached("t", {"n": 2}, counting(calls, 4.0))
    (second,) = set(folder.glob("t-*.npz")) - {entry}
    second.replace(entry)  # an entry under another entry's name: its inputs say it is not this one
    assert cached("t", {"n": 1}, counting(calls, 5.0))["x"][0] == 5.0 and other["x"][0] == 4.0
    assert len(calls) == 4


def test_off_computes_and_writes_nothing(folder, monkeypatch):
    monkeypatch.setenv("ZENFDI_CACHE", "off")
    calls: list[int] = []
    cached("t", {"n": 1}, counting(calls, 1.0))
    cached("t", {"n": 1}, counting(calls, 1.0))
    assert len(calls) == 2 and not folder.exists()


def test_an_unwritable_folder_only_costs_the_caching(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the folder would be")
    monkeypatch.setenv("ZENFDI_CACHE_DIR", str(blocker / "cache"))
    assert cached("t", {"n": 1}, counting([], 7.0))["x"][0] == 7.0


WRITER = """
import numpy as np
from zenfdi.cache import cache_folder, cached
for _ in range(30):  # remove the entry and ask again: writers keep replacing it while the others read it
    for entry in cache_folder().glob("race-*.npz"):
        entry.unlink(missing_ok=True)
    out = cached("race", {"n": 1}, lambda: {"x": np.arange(200000.0)})
    assert out["x"][-1] == 199999.0 and len(out["x"]) == 200000
"""


def test_concurrent_writers_leave_one_valid_entry(folder):
    env = {"ZENFDI_CACHE_DIR": str(folder), "PATH": "/usr/bin:/bin"}
    writers = [subprocess.Popen([sys.executable, "-c", WRITER], env=env) for _ in range(4)]
    try:
        assert [w.wait(timeout=120) for w in writers] == [0, 0, 0, 0]
    finally:
        for w in writers:
            w.kill()
    (entry,) = folder.glob("race-*.npz")
    with np.load(entry) as data:
        assert data["x"][-1] == 199999.0
    assert not list(folder.glob(".*"))


SHARER = """
import sys, time
from pathlib import Path
import numpy as np
from zenfdi.cache import cached
arrivals, log = Path(sys.argv[1]), Path(sys.argv[2])
def compute():
    with log.open("a") as out:
        out.write("computed\\n")
    deadline = time.monotonic() + 60  # until every process has asked (then, without the lock, all would compute)
    while len(list(arrivals.iterdir())) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    return {"x": np.arange(10.0)}
(arrivals / str(Path("/proc/self").resolve().name)).touch()
assert cached("decays", {"n": 1}, compute, shared=True)["x"][-1] == 9.0
"""


def test_a_shared_entry_asked_for_by_many_processes_at_once_is_computed_by_one(folder, tmp_path):
    arrivals, log = tmp_path / "arrivals", tmp_path / "computed.log"
    arrivals.mkdir()
    env = {"ZENFDI_CACHE_DIR": str(folder), "PATH": "/usr/bin:/bin"}
    askers = [subprocess.Popen([sys.executable, "-c", SHARER, str(arrivals), str(log)], env=env) for _ in range(4)]
    try:
        assert [a.wait(timeout=120) for a in askers] == [0, 0, 0, 0]
    finally:
        for a in askers:
            a.kill()
    assert log.read_text() == "computed\n"
    assert len(list(folder.glob("decays-*.npz"))) == 1
