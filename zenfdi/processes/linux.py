"""The Linux bits every process of a run shares: die with the parent, adopt orphans, exit codes.

``prctl`` is called through ``ctypes`` (no extension module); elsewhere than Linux the calls do
nothing, and the callers' other means (a closed pipe or socket, a liveliness token) tell a process
that its parent is gone.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PR_SET_CHILD_SUBREAPER = 36
PARENT_GONE = 99  # exit code of a process whose parent was already gone when it started to watch it
LINUX = sys.platform.startswith("linux")


def set_parent_death_signal() -> None:
    """SIGTERM this process when its parent dies. Only ``prctl``: safe as a ``preexec_fn`` (between fork
    and exec, where only async-signal-safe calls belong)."""
    if LINUX:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def become_subreaper() -> None:
    """Orphaned descendants are re-parented to this process rather than to init."""
    if LINUX:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1)


def returncode_of(status: int) -> int:
    """A ``waitpid`` status as ``subprocess`` reports it: the exit code, or minus the ending signal."""
    return os.waitstatus_to_exitcode(status)


def shell_code(returncode: int) -> int:
    """A ``subprocess`` return code as a shell reports it: the exit code, or 128 + the ending signal."""
    return 128 - returncode if returncode < 0 else returncode
