"""``zenfdi compose``: a docker-compose file for any scenario, with the same topology as the embedded
default: one router service, the plant, the orchestrator and one service per robot, all clients of
the router. Every service runs the ``zenfdi`` CLI of the image built by the ``Dockerfile``.

With access control (the default), the router polices its clients with the rules of the folder
``zenfdi acl`` wrote (mounted read-only into the router only), and every other service gets its own
credentials file as a compose secret (``/run/secrets/<user>``): no password is in the compose file,
and no service sees another's.
"""

from __future__ import annotations

import shlex
from pathlib import PurePosixPath
from typing import Any

import yaml

from zenfdi.access import DEFAULT_ROUTER, ORCHESTRATOR, PLANT, ROS2, robot_user
from zenfdi.endpoints import DEFAULT_PORT
from zenfdi.scenario import Scenario

ROUTER = f"tcp/router:{DEFAULT_PORT}"
BUILDER = "router"  # the one service that builds the image; the others run it and never pull it
UP = "docker compose up --build --abort-on-container-exit --exit-code-from orchestrator"
RESULTS_POLICY = "each up replaces them once its new results are complete (copy them away to keep them)"
ACL_MOUNT = "/etc/zenfdi/acl"  # the access-control folder, inside the router service
SECRETS = PurePosixPath("/run/secrets")  # where compose mounts a service's secrets


def service_users(scenario: Scenario) -> dict[str, str]:
    """The user each client service authenticates as."""
    out = {"orchestrator": ORCHESTRATOR, "plant": PLANT}
    if scenario.ros2_adapter:  # the ROS 2 adapter (docs/ros2.md), in the plant's place with a ros2 plant
        out["ros2"] = ROS2
        if scenario.plant.kind == "ros2":
            del out["plant"]
    out.update({f"agent-{robot}": robot_user(robot) for robot in range(1, scenario.robots.count + 1)})
    return out


def service_commands(scenario: Scenario, scenario_path: str, run_id: str, acl: bool = True) -> dict[str, list[str]]:
    """The ``zenfdi`` argv (without the program name) of every service."""
    users = service_users(scenario)

    def credentials(service: str) -> list[str]:
        return ["--credentials", str(SECRETS / users[service])] if acl else []

    # the plant and the agents stay until the orchestrator has written the results, so that the first
    # service to end is the orchestrator and `up --exit-code-from orchestrator` ends with the run
    common = ["--run", run_id, "--connect", ROUTER, "--wait", "120", "--exit-with-orchestrator"]
    router = ["router", "--listen", f"tcp/0.0.0.0:{DEFAULT_PORT}"]
    commands = {
        "router": [*router, "--acl", ACL_MOUNT, "--name", DEFAULT_ROUTER] if acl else router,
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
            "--force",  # each `up` replaces the previous results of this run id (RESULTS_POLICY)
            *credentials("orchestrator"),
        ],
    }
    for role in ("plant", "ros2"):
        if role in users:
            commands[role] = [role, *common, *credentials(role)]
    for robot in range(1, scenario.robots.count + 1):
        commands[f"agent-{robot}"] = ["agent", "--robot", str(robot), *common, *credentials(f"agent-{robot}")]
    return commands


def compose_document(
    scenario: Scenario, scenario_file: str, run_id: str, image: str = "zenfdi:latest", acl: str | None = "acl"
) -> dict[str, Any]:
    """``acl``: the folder ``zenfdi acl`` wrote, relative to the compose file (None: no access control)."""
    inside = str(PurePosixPath("/app/configs") / PurePosixPath(scenario_file).name)
    users = service_users(scenario)
    services: dict[str, dict[str, Any]] = {}
    for name, argv in service_commands(scenario, inside, run_id, acl is not None).items():
        service: dict[str, Any] = {"image": image}
        if name == BUILDER:
            service["build"] = "."  # built once, here; `up --build` builds it before any service starts
        else:
            service["pull_policy"] = "never"  # the image is the one the router's build made
        service |= {"command": argv, "init": True, "stop_grace_period": "5s"}
        if name == "router":
            service["ports"] = [f"{DEFAULT_PORT}:{DEFAULT_PORT}"]
            if acl is not None:
                service["volumes"] = [f"{host_path(acl)}:{ACL_MOUNT}:ro"]
        else:
            service["depends_on"] = ["router"]
            if acl is not None:
                service["secrets"] = [users[name]]
        if name == "orchestrator":
            service["volumes"] = ["./results:/results", "./configs:/app/configs:ro"]
        services[name] = service
    document: dict[str, Any] = {"name": f"zenfdi-{run_id}".lower(), "services": services}
    if acl is not None:
        folder = host_path(acl)
        document["secrets"] = {user: {"file": f"{folder}/credentials/{user}"} for user in users.values()}
    return document


def host_path(folder: str) -> str:
    """A host folder as compose wants it: relative paths start with ``./`` (else it is a volume name)."""
    path = PurePosixPath(folder)
    return str(path) if path.is_absolute() else f"./{path}"


def compose_yaml(
    scenario: Scenario, scenario_file: str, run_id: str, image: str = "zenfdi:latest", acl: str | None = "acl"
) -> str:
    flags = " --no-acl" if acl is None else "" if acl == "acl" else f" --acl {shlex.quote(acl)}"
    header = (
        f"# docker-compose for scenario {scenario.name!r}: made by\n"
        f"#   zenfdi compose {shlex.quote(scenario_file)} --run-id {run_id}{flags}\n"
        "# One Zenoh router, the plant, the orchestrator and one service per robot, all clients of the router.\n"
    )
    if acl is not None:
        header += (
            f"# The router enforces the access control in {host_path(acl)}, made (with every password, so\n"
            "# keep it private and out of version control) by\n"
            f"#   zenfdi acl {shlex.quote(scenario_file)} --run-id {run_id} --out {shlex.quote(acl)}\n"
        )
    header += (
        f"# Run it (it ends with the run and exits with the orchestrator's code):\n#   {UP}\n"
        f"# Results land in ./results/{run_id}; {RESULTS_POLICY}.\n"
    )
    document = compose_document(scenario, scenario_file, run_id, image, acl)
    return header + yaml.safe_dump(document, sort_keys=False)
