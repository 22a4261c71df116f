"""Docker: the compose file parses, every service's command is accepted by the CLI, and the shipped
file is what ``zenfdi compose`` makes today. (No Docker engine here: the same topology runs for real
in tests/live/test_emulator.py::test_compose_topology_runs_as_separate_client_processes.)"""

from __future__ import annotations

import json

import yaml

from tests.conftest import CONFIGS, ROOT
from zenfdi.cli import main


def test_compose_file_parses_and_every_service_command_is_accepted(tmp_path, capsys):
    out = tmp_path / "compose.yml"
    scenario = str(CONFIGS / "paper-experiment.yaml")
    assert main(["acl", scenario, "--run-id", "exp", "--out", str(tmp_path / "acl")]) == 0
    assert main(["compose", scenario, "--output", str(out), "--run-id", "exp"]) == 0
    document = yaml.safe_load(out.read_text())
    services, secrets = document["services"], document["secrets"]
    assert set(services) == {"router", "orchestrator", "plant", "agent-1", "agent-2", "agent-3", "agent-4"}
    capsys.readouterr()
    for name, service in services.items():
        # what the mounts put in the container, put back where it is on this machine
        mounts = {"/app/configs": str(CONFIGS), "/etc/zenfdi/acl": str(tmp_path / "acl")}
        mounts |= {f"/run/secrets/{s}": str(tmp_path / secrets[s]["file"]) for s in service.get("secrets", [])}
        # and what the compose network gives: the router's name is this machine, its port any free one
        mounts |= {"tcp/router:": "tcp/127.0.0.1:", "tcp/0.0.0.0:7447": "tcp/127.0.0.1:0"}
        argv = list(service["command"])
        for inside, outside in mounts.items():
            argv = [arg.replace(inside, outside) for arg in argv]
        assert main([*argv, "--check"]) == 0, name
        checked = json.loads(capsys.readouterr().out)
        if name != "router":
            assert service["command"][service["command"].index("--connect") + 1] == "tcp/router:7447", name
            assert checked["connect"] == ["tcp/127.0.0.1:7447"], name
            assert service["depends_on"] == ["router"]
            assert len(service["secrets"]) == 1, name  # its own credentials, no one else's
        if name.startswith("agent-"):
            assert checked["user"] == f"robot-{name.split('-')[1]}"
    assert services["orchestrator"]["command"][services["orchestrator"]["command"].index("--launch") + 1] == "none"
    passwords = [line.split(":", 1)[1] for line in (tmp_path / "acl" / "users.txt").read_text().splitlines()]
    assert not any(password in out.read_text() for password in passwords)


def test_shipped_compose_file_is_current(tmp_path):
    out = tmp_path / "compose.yml"
    assert main(["compose", "configs/paper-simulation.yaml", "--run-id", "paper-simulation", "--output", str(out)]) == 0
    assert yaml.safe_load(out.read_text()) == yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_what_the_dockerfile_copies_is_enough_to_install_and_run(tmp_path):
    # No Docker engine here: rebuild the image's /app from the Dockerfile's COPY lines alone, install
    # it into a fresh folder and run a short simulation with it. A package folder the Dockerfile forgets
    # to copy makes this fail.
    import shutil
    import subprocess
    import sys

    app = tmp_path / "app"
    app.mkdir()
    copies = [line.split()[1:-1] for line in (ROOT / "Dockerfile").read_text().splitlines() if line.startswith("COPY ")]
    for sources in copies:
        for source in sources:
            path = ROOT / source
            (shutil.copytree if path.is_dir() else shutil.copy)(path, app / source)
    site = tmp_path / "site"
    install = [
        sys.executable,
        "-m",
        "pip",
        "install",
        "--quiet",
        "--no-deps",
        "--no-build-isolation",
        "--target",
        str(site),
        str(app),
    ]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "zenfdi",
            "simulate",
            "configs/paper-simulation.yaml",
            "--out",
            str(tmp_path / "out"),
            "--no-figures",
            "--set",
            "duration=2",
        ],
        cwd=app,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tmp_path / "out" / "summary.json").exists()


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


def test_compose_builds_once_ends_with_the_run_and_runs_again(tmp_path):
    out = tmp_path / "compose.yml"
    assert main(["compose", "configs/paper-simulation.yaml", "--run-id", "p", "--output", str(out)]) == 0
    services = yaml.safe_load(out.read_text())["services"]
    # one image, built once (by the router's service); the others run it and never try to pull it
    assert [name for name, s in services.items() if "build" in s] == ["router"]
    assert {s["image"] for s in services.values()} == {"zenfdi:latest"}
    assert all(s["pull_policy"] == "never" for name, s in services.items() if name != "router")
    # re-runnable: the orchestrator replaces the results of the previous `up` instead of refusing
    assert "--force" in services["orchestrator"]["command"]
    # ends with the run: the plant and the agents stay until the orchestrator ends, so the first
    # service to end is the orchestrator, and `up --exit-code-from orchestrator` stops the router then
    for name, service in services.items():
        if name not in ("router", "orchestrator"):
            assert "--exit-with-orchestrator" in service["command"], name
    header = out.read_text().split("\nname:", 1)[0]
    assert "docker compose up --build --abort-on-container-exit --exit-code-from orchestrator" in header


def test_compose_refuses_to_overwrite_a_file_unless_forced(tmp_path, capsys):
    out = tmp_path / "compose.yml"
    out.write_text("mine\n")
    assert main(["compose", "configs/paper-simulation.yaml", "--output", str(out)]) == 2
    assert "exists (--force overwrites it)" in capsys.readouterr().err and out.read_text() == "mine\n"
    assert main(["compose", "configs/paper-simulation.yaml", "--output", str(out), "--force"]) == 0
    assert out.read_text().startswith("# docker-compose")


def test_the_build_context_leaves_out_passwords_results_and_local_environments():
    ignored = {line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()}
    assert {"acl/", "results/", ".venv/", ".git/"} <= ignored
    copied = [line.split()[1] for line in (ROOT / "Dockerfile").read_text().splitlines() if line.startswith("COPY")]
    assert not any(path.rstrip("/") + "/" in ignored for path in copied)  # nothing the image needs is left out


def test_a_process_told_to_exit_with_the_orchestrator_waits_for_its_token_to_go():
    import threading

    from zenfdi.bus.memory import MemoryBus
    from zenfdi.cli.processes import wait_until_gone
    from zenfdi.shell import StopFlag
    from zenfdi.wire.keys import Keys

    bus, keys = MemoryBus(), Keys("linger")
    token = bus.declare_alive(keys.alive_orchestrator)
    watch = bus.watch_alive(keys.alive_orchestrator)
    threading.Timer(0.3, token.undeclare).start()
    assert wait_until_gone(watch, StopFlag(), limit=10.0) is True
    again = bus.declare_alive(keys.alive_orchestrator)
    assert wait_until_gone(bus.watch_alive(keys.alive_orchestrator), StopFlag(), limit=0.3) is False  # bounded
    again.undeclare()
