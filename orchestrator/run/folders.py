"""Where a run writes, so that results are never destroyed or mixed.

A run writes into a fresh sibling folder ``.<out>.partial-<id>`` and that folder becomes ``out`` only
once the results are complete (a run interrupted by Ctrl-C has complete results for the time it
recorded). An existing ``out`` that is not empty is refused unless ``force``, which replaces it whole
at that moment; a run that fails leaves ``out`` as it was (its partial folder is kept when it holds
recorded data, for inspection, and removed otherwise).
"""

from __future__ import annotations

import logging
import secrets
import shutil
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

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
        self.work = self.out.parent / f".{self.out.name}.partial-{token}"
        self._replaced = self.out.parent / f".{self.out.name}.replaced-{token}"

    def __enter__(self) -> Path:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.work.mkdir()
        return self.work

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if kind is None:
            self.commit()
        elif any(self.work.glob("traces/*")) or _nonempty(self.work / "alarms.jsonl"):
            log.warning("the run failed; what it recorded is in %s (%s is unchanged)", self.work, self.out)
        else:
            shutil.rmtree(self.work, ignore_errors=True)

    def commit(self) -> None:
        """Move the complete results onto ``out`` (replacing what was there only now)."""
        if self.out.exists():
            self.out.rename(self._replaced)
            self.work.rename(self.out)
            shutil.rmtree(self._replaced, ignore_errors=True)
        else:
            self.work.rename(self.out)


def _nonempty(path: Path) -> bool:
    return path.exists() and path.stat().st_size > 0
