"""``zenfdi compose``: a docker-compose file for any scenario, with the same topology as the embedded
default: one router service, the plant, the orchestrator and one service per robot, all clients of
the router. Every service runs the ``zenfdi`` CLI of the image built by the ``Dockerfile``.
"""

from __future__ import annotations

import shlex
from pathlib import PurePosixPath
from typing import Any

import yaml

from zenfdi.endpoints import DEFAULT_PORT
from zenfdi.scenario import Scenario

ROUTER = f"tcp/router:{DEFAULT_PORT}"


def service_commands(scenario: Scenario, scenario_path: str, run_id: str) -> dict[str, list[str]]:
    """The ``zenfdi`` argv (without the program name) of every service."""
    common = ["--run", run_id, "--connect", ROUTER, "--wait", "120"]
    commands = {
        "router": ["router", "--listen", f"tcp/0.0.0.0:{DEFAULT_PORT}"],
        "orchestrator": [
            "run",
            scenario_path,
            "--out",
            f"/results/{run_id}",
            "--launch",
            "none",
            "--run-id",
            run_id,
            "--connect",
            ROUTER,
            "--wait",
            "120",
        ],
        "plant": ["plant", *common],
    }
    for robot in range(1, scenario.robots.count + 1):
        commands[f"agent-{robot}"] = ["agent", "--robot", str(robot), *common]
    return commands


def compose_document(
    scenario: Scenario, scenario_file: str, run_id: str, image: str = "zenfdi:latest"
) -> dict[str, Any]:
    inside = str(PurePosixPath("/app/configs") / PurePosixPath(scenario_file).name)
    services: dict[str, dict[str, Any]] = {}
    for name, argv in service_commands(scenario, inside, run_id).items():
        # every service names the same image and can build it, so `docker compose up --build` never pulls
        service: dict[str, Any] = {
            "image": image,
            "build": ".",
            "command": argv,
            "init": True,
            "stop_grace_period": "5s",
        }
        if name == "router":
            service["ports"] = [f"{DEFAULT_PORT}:{DEFAULT_PORT}"]
        else:
            service["depends_on"] = ["router"]
        if name == "orchestrator":
            service["volumes"] = ["./results:/results", "./configs:/app/configs:ro"]
        services[name] = service
    return {"name": f"zenfdi-{run_id}".lower(), "services": services}


def compose_yaml(scenario: Scenario, scenario_file: str, run_id: str, image: str = "zenfdi:latest") -> str:
    header = (
        f"# docker-compose for scenario {scenario.name!r}: made by\n"
        f"#   zenfdi compose {shlex.quote(scenario_file)} --run-id {run_id}\n"
        "# One Zenoh router, the plant, the orchestrator and one service per robot, all clients of the router.\n"
        "#   docker compose up --build        (results land in ./results/<run id>)\n"
    )
    return header + yaml.safe_dump(compose_document(scenario, scenario_file, run_id, image), sort_keys=False)
