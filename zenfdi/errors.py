"""One base exception for everything zenfdi reports to a user."""


class ZenfdiError(Exception):
    """Base of every error zenfdi raises on purpose; the CLI prints it as one line."""


class ScenarioError(ZenfdiError):
    """A scenario or campaign file that does not validate."""


class WireError(ZenfdiError):
    """A message on the bus that does not decode to what its key promises."""


class CalibrationError(ZenfdiError):
    """A calibration file that is missing or does not fit the scenario."""


class RunError(ZenfdiError):
    """A run that cannot start or go on (a process did not appear, a port is taken, ...)."""


class ImplausibleError(WireError):
    """A message that decodes but that its sender cannot have sent now (wrong key, impossible time or
    sequence number, a second final report, values out of range); ``cause`` names which, for the
    drop counters (:mod:`zenfdi.plausibility`)."""

    def __init__(self, cause: str, detail: str) -> None:
        super().__init__(f"{cause}: {detail}")
        self.cause = cause
