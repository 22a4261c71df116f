"""Lockstep runs of a campaign forked from the one fork server (:mod:`zenfdi.processes.forkserver`),
which has imported the command and the runner once, so that each run costs its computation and not
the interpreter's start and imports again.

Each child is ``zenfdi simulate SOURCE --out OUT --no-figures`` (its one-line errors and exit codes:
0, 2 for an error, 130 interrupted), its output in the run's output file. The server ignores Ctrl-C;
the campaign interrupts its runs itself, by PID.
"""

from __future__ import annotations

import os
from pathlib import Path

from zenfdi.processes.forkserver import Forked, ForkServer

ENTRY = "zenfdi.cli:main"
PRELOAD = ("zenfdi.cli", "zenfdi.cli.runs", "zenfdi.orchestrator.lockstep.runner", "zenfdi.orchestrator.run.folders")


class LockstepForks:
    """The campaign's side: start the fork server, fork runs from it, wait for their exit codes."""

    def __init__(self) -> None:
        self.server = ForkServer(ENTRY, PRELOAD, os.environ, stdout=None)

    def start(self, source: Path, out: Path, output: Path) -> Forked:
        """Fork one run, its output into the file ``output``; its handle."""
        fd = os.open(output, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.server.request(out.name, ["simulate", str(source), "--out", str(out), "--no-figures"], None, fd)
        reply = self.server.started(None)
        if not reply or "pid" not in reply:
            said = reply.get("error", "it ended") if reply else "it ended"
            raise RuntimeError(f"the fork server did not fork the run: {said}")  # internal: it ends only when asked
        return self.server.child(reply["pid"])

    def close(self) -> None:
        """No more runs (every run has been waited for): the server exits."""
        self.server.close()
