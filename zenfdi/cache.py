"""A content-addressed cache of computed arrays on this host (the thresholds' terms), shared by every
process and run that asks for the same thing.

An entry is named by the SHA-256 of everything its computation depends on (what it is, a version,
every input, arrays by dtype, shape and bytes) and holds those inputs beside the arrays; an entry
that does not load or whose inputs differ is ignored and computed anew. Writers write aside and
rename (atomic on one file system), so concurrent processes at worst compute the same entry twice;
an entry marked shared (one that every process of a run needs at the same moment) is computed by
one of them under an advisory lock (``.<entry>.lock``, left in place) while the others wait and then
read it; where no lock can be taken they compute it side by side.

Location: ``$ZENFDI_CACHE_DIR``, else ``$XDG_CACHE_HOME/zenfdi``, else ``~/.cache/zenfdi``.
``ZENFDI_CACHE=off`` turns it off. A folder that cannot be written turns it off for that process (with
a debug line); removing the folder is always safe.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import secrets
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

VERSION = 1  # of the entries' layout
Arrays = dict[str, np.ndarray]


def cache_folder() -> Path | None:
    """Where entries live, or None when the cache is off."""
    if os.environ.get("ZENFDI_CACHE", "").lower() in ("off", "0", "no", "false"):
        return None
    explicit = os.environ.get("ZENFDI_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "zenfdi"


def _canonical(value: Any) -> Any:
    """Inputs as JSON-able values; arrays by dtype, shape and a digest of their bytes."""
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value)
        return {
            "dtype": data.dtype.str,
            "shape": list(data.shape),
            "sha256": hashlib.sha256(data.tobytes()).hexdigest(),
        }
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    if isinstance(value, float):
        return float.hex(value)  # exact
    if isinstance(value, np.integer | np.floating):
        return _canonical(value.item())
    if value is None or isinstance(value, bool | int | str):
        return value
    raise TypeError(f"cannot key a cache entry on {type(value).__name__}")  # internal: callers pass plain values


def cached(kind: str, inputs: Mapping[str, Any], compute: Callable[[], Arrays], shared: bool = False) -> Arrays:
    """``compute()`` for these ``inputs``, from the cache when an entry holds it (and into it when not).

    ``shared``: an entry many processes of the host need at once (every agent of a run): one computes
    it while the others wait on a lock and then read it, instead of all computing it side by side.
    """
    folder = cache_folder()
    if folder is None:
        return compute()
    described = json.dumps({"kind": kind, "version": VERSION, "inputs": _canonical(inputs)}, sort_keys=True)
    name = hashlib.sha256(described.encode()).hexdigest()
    path = folder / f"{kind}-{name}.npz"
    found = _read(path, described)
    if found is not None:
        return found
    with _exclusive(folder, path) if shared else contextlib.nullcontext():
        found = _read(path, described) if shared else None  # written while this process waited
        if found is not None:
            return found
        arrays = compute()
        _write(folder, path, described, arrays)
    return arrays


@contextlib.contextmanager
def _exclusive(folder: Path, path: Path) -> Iterator[None]:
    """Held by one process of the host at a time for ``path`` (an advisory lock, which the system
    releases when its holder ends, however it ends); nothing is held if the folder cannot be written."""
    handle = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = (folder / f".{path.stem}.lock").open("a")
    except OSError as exc:
        log.debug("cache folder %s not writable (%s): not locked", folder, exc)
    if handle is None:
        yield
        return
    with handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        except OSError as exc:  # e.g. ENOLCK on a network file system without a lock service
            log.debug("cache entry %s not lockable (%s): computed unlocked", path, exc)
        yield


def _read(path: Path, described: str) -> Arrays | None:
    try:
        with np.load(path, allow_pickle=False) as entry:
            if str(entry["described"]) != described:
                log.debug("cache entry %s is for other inputs: ignored", path)
                return None
            return {name: entry[name] for name in entry.files if name != "described"}
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        log.debug("cache entry %s does not load (%s): ignored", path, exc)
        return None


def _write(folder: Path, path: Path, described: str, arrays: Arrays) -> None:
    aside = folder / f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.npz"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        np.savez(aside, described=np.array(described), **arrays)  # type: ignore[arg-type]
        aside.replace(path)
    except OSError as exc:
        log.debug("cache folder %s not writable (%s): not cached", folder, exc)
        with contextlib.suppress(OSError):
            aside.unlink(missing_ok=True)
