"""Several hosts for real: Linux network namespaces on a virtual switch stand in for machines
(tests/support/netns.py), each with its own router, running the commands of docs/deployment.md's "Across hosts"
and the compose file's services. Skipped, with the reason, where namespaces cannot be made.

Every namespace, veth and process is removed when a test ends, whatever the way it ends; what a
run leaves running is checked before that."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.conftest import scenario_variant
from tests.live.test_acl_live import SCENARIO, SHORT, assert_detects_like_lockstep
from tests.support.certs import make_team
from tests.support.netns import Lan, unavailable
from tests.support.processes import ROOT, Zenfdi, pid_alive, wait_until
from zenfdi.access import ORCHESTRATOR, PLANT, robot_user
from zenfdi.orchestrator.run.status import START_LOG, wall_of
from zenfdi.scenario import scenario_to_yaml
from zenfdi.wire.keys import Keys

pytestmark = [pytest.mark.integration, pytest.mark.skipif(bool(reason := unavailable()), reason=reason)]

PORT = 7447
ON_A, ON_B = (1, 2), (3, 4, 5)  # cross-host arcs: 2->3 (A to B), 4->2 and 5->1 (B to A)


def on(lan: Lan, host: str, processes: list[int], *args: str) -> Zenfdi:
    return Zenfdi(*args, registry=processes, prefix=lan.exec(host))


def summary_of(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def two_hosts(lan: Lan, tmp: Path, processes: list[int], proto: str, run: str, *run_args: str):
    """The two machines of docs/deployment.md: on A the orchestrator (the hub router), the plant, robots 1-2; on B
    a router joined to A and robots 3-5. Returns (orchestrator, processes on A, router B, agents on B)."""
    acl, certs = str(tmp / "acl"), str(tmp / "certs")
    tls = ["--tls", certs] if proto == "tls" else []
    orchestrator = on(
        lan, "host-a", processes,
        "run", SCENARIO, "--run-id", run, "--acl", acl, "--listen", f"{proto}/0.0.0.0:{PORT}", "--launch", "none",
        "--out", str(tmp / "run"), "--no-figures", *tls, *run_args,
    )  # fmt: skip
    orchestrator.expect(f"run {run}: router on {proto}/0.0.0.0:{PORT}, access control from the graph", 60)
    local = ["--run", run, "--connect", f"{proto}/localhost:{PORT}", *tls]
    credentials = f"{acl}/credentials/"
    a_side = [on(lan, "host-a", processes, "plant", *local, "--credentials", credentials + PLANT)]
    for robot in ON_A:
        user = robot_user(robot)
        a_side.append(
            on(lan, "host-a", processes, "agent", "--robot", str(robot), *local, "--credentials", credentials + user)
        )
    router_b = on(
        lan, "host-b", processes,
        "router", "--acl", acl, "--name", "b", "--listen", f"{proto}/localhost:{PORT}",
        "--connect", f"{proto}/router-a:{PORT}", *tls,
    )  # fmt: skip
    router_b.expect("router \\| listening on", 30)
    b_side = []
    for robot in ON_B:
        user = robot_user(robot)
        b_side.append(
            on(lan, "host-b", processes, "agent", "--robot", str(robot), *local, "--credentials", credentials + user)
        )
    return orchestrator, a_side, router_b, b_side


def make_acl(tmp: Path, processes: list[int], run: str, *options: str) -> None:
    made = Zenfdi(
        "acl", SCENARIO, "--run-id", run, "--routers", "a", "b", "--out", str(tmp / "acl"), *options, registry=processes
    )
    assert made.wait(timeout=30) == 0, made.lines


def test_two_hosts_over_mutual_tls_detect_as_one_host(tmp_path, processes):
    make_acl(tmp_path, processes, "two-hosts", "--tls", "mutual")
    users = [*(robot_user(i) for i in range(1, 6)), PLANT, ORCHESTRATOR]
    make_team(tmp_path / "certs", users, {"router-a": ("router-a", "host-a"), "router-b": ("router-b", "host-b")})
    with Lan(["host-a", "host-b"], {"host-a": ["router-a"], "host-b": ["router-b"]}) as lan:
        orchestrator, a_side, router_b, b_side = two_hosts(lan, tmp_path, processes, "tls", "two-hosts", *SHORT)
        orchestrator.expect(r"t = 0 at ", 90)
        # robot 3's credentials and certificate on B: robot 2's y (its in-neighbour, on A) comes across
        # the link; robot 1's does not, whatever it subscribes to: B polices its own clients
        keys = Keys("two-hosts")
        spy = subprocess.run(
            [
                *lan.exec("host-b"), sys.executable, "-m", "tests.support.spy",
                f"tls/localhost:{PORT}", str(tmp_path / "acl"),
                robot_user(3), "3", "--tls", str(tmp_path / "certs"),
                "--expr", keys.y(2), "--expr", keys.y(1), "--expr", f"{keys.root}/**", "--expr", keys.alarms,
            ],
            cwd=ROOT, capture_output=True, text=True, timeout=60, check=True,
        )  # fmt: skip
        heard = json.loads(spy.stdout.splitlines()[-1])
        assert heard.pop(keys.y(2)) > 50 and set(heard.values()) == {0}, spy.stdout
        assert orchestrator.wait(timeout=150) == 0, "\n".join(orchestrator.lines[-30:])
        for process in a_side + b_side:
            assert process.wait(timeout=15) == 0, process.lines[-5:]
        router_b.signal(signal.SIGINT)
        assert router_b.wait(timeout=10) == 0
    summary = summary_of(tmp_path / "run")
    assert summary["interrupted"] is None and summary["lost_agents"] == []
    links = summary["network"]["links"]
    for arc in ("2->3", "4->2", "5->1"):  # across the hosts, through both routers
        assert links[arc]["delivered"] >= 0.98 * links[arc]["sent"], (arc, links[arc])
    assert_detects_like_lockstep(summary, tmp_path)


def test_cutting_the_link_between_hosts_stops_the_far_agents_and_the_run_still_writes_results(tmp_path, processes):
    make_acl(tmp_path, processes, "cut")
    with Lan(["host-a", "host-b"], {"host-a": ["router-a"], "host-b": ["router-b"]}) as lan:
        orchestrator, a_side, router_b, b_side = two_hosts(
            lan, tmp_path, processes, "tcp", "cut", "--set", "duration=14", "--set", "faults=[]"
        )
        start = wall_of(orchestrator.expect(START_LOG, 90).group(1))
        assert wait_until(lambda: time.time() > start + 3.0, 20.0)  # the run clock at t = 3 s
        lan.cut("host-b")
        # they stop once the orchestrator's liveliness lapses (3 s lease); a loaded host may take longer
        assert wait_until(lambda: not any(pid_alive(p.process.pid) for p in b_side), 15.0), "agents on B still run"
        for robot in ON_B:
            orchestrator.expect(f"agent {robot} lost at t = ", 10)
        assert orchestrator.wait(timeout=60) == 0, "\n".join(orchestrator.lines[-30:])
        for process in a_side:
            assert process.wait(timeout=15) == 0
        for process in b_side:
            assert process.wait(timeout=1) == 0
        router_b.signal(signal.SIGINT)
        assert router_b.wait(timeout=10) == 0
        left = [p for p in processes if pid_alive(p)]
        assert not left, f"left running: {left}"
    summary = summary_of(tmp_path / "run")
    assert summary["interrupted"] is None and summary["recorded_until"] > 13.0
    lost = {entry["robot"]: entry["t"] for entry in summary["lost_agents"]}
    assert set(lost) == set(ON_B) and all(3.0 < t < 8.0 for t in lost.values()), lost
    timeouts = {e["robot"] for e in summary["plant_events"] if e["what"] == "command_timeout"}
    assert timeouts == set(ON_B)
    for robot in ON_A:  # the near side went on to the end
        assert summary["agents"][str(robot)]["ticks"] > 0.95 * 14 * 50
    with np.load(tmp_path / "run" / "traces" / "observer-1.npz") as trace:
        assert trace["t"][-1] > 13.0 and np.isfinite(trace["residual"]).all()


def _mounts(service: dict, document: dict, base: Path) -> dict[str, Path]:
    """Container path -> path here, for what compose would mount into ``service``."""
    mounts: dict[str, Path] = {}
    for volume in service.get("volumes", []):
        outside, inside = volume.split(":")[:2]
        mounts[inside] = (base / outside).resolve()
    for secret in service.get("secrets", []):
        mounts[f"/run/secrets/{secret}"] = (base / document["secrets"][secret]["file"]).resolve()
    return mounts


def _outside(argv: list[str], mounts: dict[str, Path], service: str) -> list[str]:
    """``argv`` with container paths put back where they are here; a path nothing mounts fails the test."""
    out = []
    for arg in argv:
        if not arg.startswith("/"):
            out.append(arg)
            continue
        inside = max((m for m in mounts if arg == m or arg.startswith(m + "/")), key=len, default=None)
        assert inside is not None, f"{service}: {arg} is not mounted into the service"
        out.append(str(mounts[inside]) + arg[len(inside) :])
    return out


def test_the_compose_file_runs_end_to_end_with_one_namespace_per_service(tmp_path, processes):
    # a short variant of the paper scenario, where the compose file expects its configs
    project = tmp_path / "project"
    (project / "configs").mkdir(parents=True)
    short = scenario_variant(
        duration=8.0, faults=[{"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 4.0}]
    )
    (project / "configs" / "short.yaml").write_text(scenario_to_yaml(short))
    run_id = "compose"
    made = Zenfdi(
        "acl",
        str(project / "configs" / "short.yaml"),
        "--run-id",
        run_id,
        "--out",
        str(project / "acl"),
        registry=processes,
    )
    assert made.wait(timeout=30) == 0, made.lines
    compose = Zenfdi(
        "compose", str(project / "configs" / "short.yaml"), "--run-id", run_id, "--output",
        str(project / "docker-compose.yml"), registry=processes,
    )  # fmt: skip
    assert compose.wait(timeout=30) == 0, compose.lines
    document = yaml.safe_load((project / "docker-compose.yml").read_text())
    services = document["services"]
    router_port = int(services["router"]["ports"][0].split(":")[1])
    assert f"tcp/0.0.0.0:{router_port}" in services["router"]["command"]
    started: dict[str, Zenfdi] = {}
    with Lan(list(services)) as lan:
        order = sorted(services, key=lambda name: len(services[name].get("depends_on", [])))
        for name in order:
            service = services[name]
            argv = _outside(service["command"], _mounts(service, document, project), name)
            started[name] = on(lan, name, processes, *argv)
            if name == "router":
                started[name].expect("router \\| listening on", 30)
        orchestrator = started["orchestrator"]
        assert orchestrator.wait(timeout=120) == 0, "\n".join(orchestrator.lines[-30:])
        for name, process in started.items():
            if name not in ("router", "orchestrator"):
                assert process.wait(timeout=15) == 0, (name, process.lines[-5:])
        started["router"].signal(signal.SIGINT)
        assert started["router"].wait(timeout=10) == 0
    results = project / "results" / run_id  # the orchestrator's ./results:/results volume
    summary = summary_of(results)
    assert summary["false_alarms"] == [] and summary["faults"][0]["detected_by_all"], summary["faults"]
    assert set(summary["agents"]) == {"1", "2", "3", "4", "5"}
    passwords = [line.split(":", 1)[1] for line in (project / "acl" / "users.txt").read_text().splitlines()]
    text = (project / "docker-compose.yml").read_text()
    assert not any(password in text for password in passwords)
