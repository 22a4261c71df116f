"""Exclusive claims on folders, held by a process for as long as it lives.

A claim is an ``flock`` on a lock file: the kernel holds it for the open file, so it ends with the
process however the process ends (exit, crash, kill -9) and with the machine (a reboot), and a claim
file left behind claims nothing. Used for the one owner of a results folder and to recognise the
private folders of runs that died without cleaning up.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import shutil
import stat
import tempfile
import time
from pathlib import Path

log = logging.getLogger(__name__)

CLAIM_SUFFIX = ".claim"  # <folder>.claim beside a private folder: held by its owner's process while it runs
SETTLING_S = 10.0  # s: a younger folder may be one whose owner has made it but not claimed it yet


class Claim:
    """A held claim on ``path`` (the lock file); :meth:`release` gives it up and removes the file."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path, self._fd = path, fd

    @classmethod
    def take(cls, path: Path) -> Claim | None:
        """The claim on ``path``, created if need be, or None while another process holds it. Raises
        OSError when the file cannot be created (a folder one cannot write in)."""
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return None
            try:
                same = os.fstat(fd).st_ino == path.stat().st_ino
            except FileNotFoundError:
                same = False
            if same:  # not a file its last owner removed between our open and our lock
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                return cls(path, fd)
            os.close(fd)

    def release(self) -> None:
        if self._fd < 0:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = -1


def holder(path: Path) -> str:
    """Who holds the claim on ``path``, as written in it ("process 1234"), for messages."""
    try:
        pid = path.read_text().strip()
    except OSError:
        return "another process"
    return f"process {pid}" if pid.isdigit() else "another process"


def private_folder(prefix: str) -> tuple[Path, Claim]:
    """A fresh private folder (0700) in the temporary directory, claimed by this process until it ends."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    claim = Claim.take(claim_of(folder))
    if claim is None:  # a folder just made by mkdtemp: nobody else can hold it
        raise OSError(f"{folder}: claimed by {holder(claim_of(folder))}")
    return folder, claim


def claim_of(folder: Path) -> Path:
    """The claim file of a private folder, beside it (the folder's own content stays the owner's)."""
    return folder.parent / f"{folder.name}{CLAIM_SUFFIX}"


def remove_abandoned(prefix: str, what: str, where: Path | None = None) -> list[Path]:
    """Remove this user's folders ``<where>/<prefix>*`` (default: the temporary directory) that hold a
    claim file nobody holds (their run is gone), saying so; the folders removed. A folder without a
    claim file is not one of ours to judge, and is left alone."""
    removed = []
    young = time.time() - SETTLING_S
    for folder in sorted((where or Path(tempfile.gettempdir())).glob(f"{prefix}*")):
        try:
            status = folder.lstat()
            if not stat.S_ISDIR(status.st_mode) or status.st_uid != os.getuid() or status.st_mtime > young:
                continue
            if not claim_of(folder).is_file():
                continue
            claim = Claim.take(claim_of(folder))
        except OSError:
            continue
        if claim is None:  # its run is alive
            continue
        shutil.rmtree(folder, ignore_errors=True)
        claim.release()
        log.warning("removed %s of a run that ended without cleaning up: %s", what, folder)
        removed.append(folder)
    return removed
