from __future__ import annotations

import logging
import signal
from pathlib import Path
from typing import Any

import pytest

from zenfdi.scenario import Scenario, read_yaml, scenario_from_dict, set_dotted

ROOT = Path(__file__).resolve().parent.parent

# A pytest started in the background by a non-interactive shell (`cmd &`) ignores SIGINT, and an
# ignored signal stays ignored across exec: every process a test starts would then ignore the Ctrl-C
# the test sends it. A handled signal is reset to its default at exec, so handle it here.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
CONFIGS = ROOT / "configs"
PRISTINE_LOGGER = (logging.getLogger("zenfdi").handlers[:], logging.getLogger("zenfdi").level)


def scenario_variant(name: str = "paper-simulation", **overrides: Any) -> Scenario:
    """A shipped scenario with dotted-key overrides (``agents__rate=25`` style keys use ``__`` for dots)."""
    data = read_yaml(CONFIGS / f"{name}.yaml")
    for key, value in overrides.items():
        data = set_dotted(data, key.replace("__", "."), value)
    return scenario_from_dict(data, base_dir=CONFIGS)


@pytest.fixture(autouse=True, scope="session")
def threshold_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tests' own threshold cache (zenfdi.cache), shared by every test and the processes they start."""
    import os

    folder = tmp_path_factory.mktemp("zenfdi-cache")
    os.environ["ZENFDI_CACHE_DIR"] = str(folder)
    return folder


@pytest.fixture(autouse=True)
def zenfdi_logger():
    """The ``zenfdi`` logger as the session found it, before and after each test: running the CLI
    in-process (in a test or in a fixture of wider scope) configures it (a handler on that moment's
    stderr, no propagation), which must not take the next test's caplog away."""
    import logging

    logger = logging.getLogger("zenfdi")

    def pristine() -> None:
        logger.handlers[:], logger.level, logger.propagate = PRISTINE_LOGGER[0][:], PRISTINE_LOGGER[1], True

    pristine()
    yield
    pristine()


@pytest.fixture
def noise_free() -> dict[str, Any]:
    return {"plant__measurement_noise": 0.0, "plant__model_uncertainty": 0.0}


@pytest.fixture
def processes():
    """PIDs a test starts; at the end every one must be gone by itself (then they are killed anyway)."""
    from tests.support.processes import reap

    pids: list[int] = []
    yield pids
    left = reap(pids)
    assert not left, f"processes left behind: {left}"
