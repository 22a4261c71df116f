"""Where a run writes, so that results are never destroyed or mixed.

A run writes into a fresh sibling folder ``.<out>.partial-<id>`` and that folder becomes ``out`` only
once the results are complete (a run interrupted by Ctrl-C has complete results for the time it
recorded). An existing ``out`` that is not empty is refused unless ``force``, which replaces it whole
at that moment; a run that fails leaves ``out`` as it was (its partial folder is kept when it holds
recorded data, for inspection, and removed otherwise).

One run owns a results folder: it claims ``.<out>.claim`` beside it (:mod:`zenfdi.claims`, gone with
the process whatever its end), and a second run on the same ``out`` is refused at its start, the first
untouched. A folder that cannot be written in is refused before the run; an ``out`` that is a mount
point (nothing can be renamed onto it) gets its partial folder inside, whose entries move up at the
end; a final move that fails anyway keeps the results where they are, and says where.
"""

from __future__ import annotations

import logging
import os
import secrets
import shutil
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from zenfdi.claims import Claim, holder
from zenfdi.errors import RunError

log = logging.getLogger(__name__)


class ResultsFolder:
    """The run's ``--out``: written in a partial folder beside it and put in place only once complete
    (replacing a non-empty one only with ``--force``)."""

    def __init__(self, out: Path, force: bool = False, inputs: Sequence[Path] = ()) -> None:
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise RunError(f"--out: expected a folder but {self.out} is a file")
        resolved = self.out.resolve()
        for path in inputs:
            if resolved in Path(path).resolve().parents:
                raise RunError(
                    f"--out: expected a folder that does not hold the run's input, but {path} is inside {self.out}"
                )
        held = sorted(p.name for p in self.out.iterdir()) if self.out.is_dir() else []
        if held and not force:
            raise RunError(
                f"--out: expected a new or empty folder but {self.out} holds {len(held)} entries "
                f"({', '.join(held[:3])}{', ...' if len(held) > 3 else ''}); "
                "choose another or pass --force to replace it"
            )
        token = secrets.token_hex(3)
        self.inside = self.out.is_dir() and _mount_point(self.out)  # a rename onto it would fail: work inside
        where = self.out if self.inside else self.out.parent
        _check_writable(where)
        self.work = where / f".{self.out.name}.partial-{token}"
        self._replaced = where / f".{self.out.name}.replaced-{token}"
        self._claim: Claim | None = None

    def __enter__(self) -> Path:
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            claim_path = self.out.parent / f".{self.out.name}.claim"
            self._claim = Claim.take(claim_path)
            if self._claim is None:
                raise RunError(
                    f"--out: expected a folder no other run writes to but {holder(claim_path)} is writing "
                    f"to {self.out}; choose another or wait for it to end"
                )
            self.work.mkdir()
        except OSError as exc:
            self._release()
            raise RunError(f"--out: cannot write in {self.out.parent}: {exc.strerror or exc}") from None
        except RunError:
            self._release()
            raise
        return self.work

    def _release(self) -> None:
        if self._claim is not None:
            self._claim.release()
            self._claim = None

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        try:
            if kind is None:
                try:
                    self.commit()
                except OSError as exc:
                    raise RunError(
                        f"--out: the results could not be moved to {self.out} ({exc.strerror or exc}); "
                        f"they are complete in {self.work}"
                    ) from None
            elif any(self.work.glob("traces/*")) or _nonempty(self.work / "alarms.jsonl"):
                log.warning("the run failed; what it recorded is in %s (%s is unchanged)", self.work, self.out)
            else:
                shutil.rmtree(self.work, ignore_errors=True)
        finally:
            self._release()

    def commit(self) -> None:
        """Move the complete results onto ``out`` (replacing what was there only now)."""
        if self.inside:  # out is a mount point: its old entries go, the partial folder's move up
            for entry in self.out.iterdir():
                if entry == self.work:
                    continue
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
            for entry in self.work.iterdir():
                entry.rename(self.out / entry.name)
            self.work.rmdir()
        elif self.out.exists():
            self.out.rename(self._replaced)
            self.work.rename(self.out)
            shutil.rmtree(self._replaced, ignore_errors=True)
        else:
            self.work.rename(self.out)


def _mount_point(folder: Path) -> bool:
    """Whether ``folder`` is on another file system than its parent (renaming onto it fails)."""
    try:
        return os.path.ismount(folder) or folder.stat().st_dev != folder.resolve().parent.stat().st_dev
    except OSError:
        return False


def _check_writable(where: Path) -> None:
    """Refuse, in one line, a folder to write in (or its nearest existing ancestor) that cannot be written."""
    probe = where
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        read_only = bool(os.statvfs(probe).f_flag & os.ST_RDONLY)
    except OSError:
        read_only = False
    if read_only:
        raise RunError(f"--out: expected a folder one can write in but {probe} is on a read-only file system")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise RunError(f"--out: expected a folder one can write in but {probe} is not writable")


def _nonempty(path: Path) -> bool:
    return path.exists() and path.stat().st_size > 0
