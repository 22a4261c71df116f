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
