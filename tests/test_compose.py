"""Docker: the compose file parses, every service's command is accepted by the CLI, and the shipped
file is what ``zenfdi compose`` makes today. (No Docker engine here: the same topology runs for real
in tests/test_emulator.py::test_compose_topology_runs_as_separate_client_processes.)"""

from __future__ import annotations

import json

import yaml

from tests.conftest import CONFIGS, ROOT
from zenfdi.cli import main


def test_compose_file_parses_and_every_service_command_is_accepted(tmp_path, capsys):
    out = tmp_path / "compose.yml"
    assert main(["compose", str(CONFIGS / "paper-experiment.yaml"), "--output", str(out), "--run-id", "exp"]) == 0
    services = yaml.safe_load(out.read_text())["services"]
    assert set(services) == {"router", "orchestrator", "plant", "agent-1", "agent-2", "agent-3", "agent-4"}
    capsys.readouterr()
    for name, service in services.items():
        argv = [a.replace("/app/configs", str(CONFIGS)) for a in service["command"]]
        assert main([*argv, "--check"]) == 0, name
        checked = json.loads(capsys.readouterr().out)
        if name != "router":
            assert checked["connect"] == ["tcp/router:7447"], name
            assert service["depends_on"] == ["router"]
    assert services["orchestrator"]["command"][services["orchestrator"]["command"].index("--launch") + 1] == "none"


def test_shipped_compose_file_is_current(tmp_path):
    out = tmp_path / "compose.yml"
    assert main(["compose", "configs/paper-simulation.yaml", "--run-id", "paper-simulation", "--output", str(out)]) == 0
    assert yaml.safe_load(out.read_text()) == yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_dockerfile_installs_the_package_and_runs_the_cli():
    text = (ROOT / "Dockerfile").read_text()
    for folder in ("zenfdi", "agents", "plant", "orchestrator", "configs"):
        assert f"COPY {folder} " in text
    assert 'ENTRYPOINT ["zenfdi"]' in text


def test_bad_cli_arguments_are_one_line_errors(capsys):
    for argv, needle in (
        (["agent", "--robot", "0", "--run", "r", "--connect", "tcp/127.0.0.1:1"], "--robot"),
        (["agent", "--robot", "1", "--run", "bad id!", "--connect", "tcp/127.0.0.1:1"], "run id"),
        (["plant", "--run", "r", "--connect", "127.0.0.1:7447"], "PROTO/ADDRESS"),
        (["run", str(CONFIGS / "paper-simulation.yaml"), "--out", "x", "--wait", "-1", "--check"], "--wait"),
    ):
        assert main(argv) != 0
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
