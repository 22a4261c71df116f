"""The plan of one emulator run, built from the scenario and the options of ``zenfdi run`` before
anything starts: who the router is, which login and TLS files this process presents, which access
control the router enforces, which launcher starts the plant and the agents. ``cmd_run`` only parses
its arguments; this module holds the deployment policy.

As the router (the default, with only listen endpoints or none), the orchestrator polices its clients
with rules from the graph: fresh credentials for this run unless ``--acl DIR`` gives a deployment's,
none with ``--no-acl``. As a client (``--connect``), policing is its router's business; it presents
its credentials.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from zenfdi.access import DEFAULT_ROUTER, INJECT, ORCHESTRATOR, Mesh, process_users, router_user
from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.bus.connection import Login, Tls
from zenfdi.claims import private_folder, remove_abandoned
from zenfdi.deployment import AclFolder, login_for, read_acl, tls_files, write_acl
from zenfdi.errors import RunError
from zenfdi.orchestrator.results.summary import Summary
from zenfdi.orchestrator.run.folders import ResultsFolder
from zenfdi.orchestrator.run.footprint import describe as describe_footprint
from zenfdi.orchestrator.run.footprint import estimate
from zenfdi.orchestrator.run.preflight import preflight
from zenfdi.scenario import Scenario
from zenfdi.shell import USER_STOPS, StopFlag
from zenfdi.wire.keys import check_run_id

log = logging.getLogger(__name__)

STOP_CLOSE_S = 0.5  # s the orchestrator's session may take to close after a user's stop (then it exits anyway)


@dataclass(frozen=True)
class RunOptions:
    """What the user asked of one emulator run (the options of ``zenfdi run``, endpoints checked)."""

    scenario_file: Path
    out: Path
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    wait: float = 30.0
    launch: Literal["all", "none"] = "all"
    run_id: str | None = None
    acl: str | None = None  # a deployment's access-control folder (zenfdi acl)
    no_acl: bool = False
    credentials: str | None = None  # this process's user:password file
    tls: str | None = None  # folder of the TLS files
    force: bool = False
    figures: bool = True
    log_level: str = "info"
    mcap: bool = True  # run.mcap (False: --no-mcap); the scenario's outputs.mcap: false also turns it off
    live: str | None = None  # [HOST:]PORT of the live Foxglove server (--live)


@dataclass(frozen=True)
class RunPlan:
    """One emulator run as it will start: the run id, the Zenoh mode and endpoints, the age bound the
    preflight admitted, this process's login and TLS files, the deployment's access control (if given)."""

    scenario: Scenario
    options: RunOptions
    run_id: str
    mode: Literal["router", "client"]
    listen: list[str]
    connect: list[str]
    age: AgeBound
    login: Login | None
    tls: Tls | None
    acl: AclFolder | None
    folder: ResultsFolder
    stop: StopFlag = field(default_factory=StopFlag, compare=False)  # set by SIGINT/SIGTERM once the run runs

    @property
    def stopped_by_user(self) -> bool:
        """Stopped by SIGINT or SIGTERM: the user wants out, now."""
        return self.stop.reason in USER_STOPS

    @property
    def router(self) -> bool:
        return self.mode == "router"

    @property
    def agents_here(self) -> bool:
        return self.options.launch == "all"

    @classmethod
    def build(cls, scenario: Scenario, options: RunOptions) -> RunPlan:
        """The plan, or a one-line refusal of what cannot work (before anything starts)."""
        from zenfdi.endpoints import loopback_endpoint
        from zenfdi.orchestrator.run.orchestrator import default_run_id

        if options.no_acl and options.acl:
            raise RunError("--no-acl: expected either --no-acl or --acl DIR but found both")
        acl = given_acl(options.acl, scenario)
        run_id = check_run_id(options.run_id) if options.run_id else acl.run if acl else default_run_id(scenario)
        if acl:
            acl.check_run(run_id)
            acl.check_tls(options.tls)
        listen, connect = list(options.listen), list(options.connect)
        if not listen and not connect:
            listen = [loopback_endpoint()]
        mode: Literal["router", "client"] = "client" if connect else "router"  # only listening: the router
        agents_here = options.launch == "all"
        age = preflight(scenario, "emulator", options.out, agents_here)  # refused here, as at a real start
        folder = ResultsFolder(options.out, options.force, inputs=[options.scenario_file])
        router = mode == "router"
        login = None if router else login_for(ORCHESTRATOR, options.credentials, os.environ)
        if login is None and not router and acl is not None:
            login = acl.login(ORCHESTRATOR)
        tls = tls_files(options.tls, router_user(acl.mesh.hub if acl else DEFAULT_ROUTER) if router else ORCHESTRATOR)
        return cls(scenario, options, run_id, mode, listen, connect, age, login, tls, acl, folder)

    def describe(self) -> dict[str, Any]:
        """What ``--check`` prints: what would run, policed or not, as whom, and what it needs."""
        options = self.options
        described = {
            "run_id": self.run_id,
            "mode": self.mode,
            "listen": self.listen,
            "connect": self.connect,
            "launch": options.launch,
        }
        policed = (self.router and not options.no_acl) or self.login is not None
        bound = {"max_age": self.age.max_age, "proven": self.age.proven}
        user = self.login and self.login.user
        need = describe_footprint(estimate(self.scenario, "emulator", self.age, self.agents_here))
        return {**described, "scenario": self.scenario.name, "acl": policed, "user": user, **bound, **need}

    def run(self) -> Summary:
        """Open the bus (as router or client), launch the plant and the agents, run to the end."""
        from zenfdi.bus.zenoh_bus import CLOSE_WITHIN_S, ZenohBus, zenoh_config
        from zenfdi.endpoints import reachable_from_here
        from zenfdi.orchestrator.foxglove.outlets import start_live
        from zenfdi.orchestrator.run.orchestrator import Orchestrator
        from zenfdi.processes.children import ForkLauncher, NoLauncher, ProcessLauncher, forking_supported
        from zenfdi.shell import install_stop_signals

        options, scenario, router, acl = self.options, self.scenario, self.router, self.acl
        with contextlib.ExitStack() as stack:
            if acl is None and router and not options.no_acl:
                acl = private_acl(stack, scenario, self.run_id)
            conf = zenoh_config(
                self.mode,
                self.listen,
                self.connect,
                base=acl.router_config(acl.mesh.hub) if acl and router else None,
                users_file=acl.users_file if acl and router else None,
                login=self.login,
                tls=self.tls,
            )
            extra = ("--log-level", options.log_level, *(("--tls", options.tls) if options.tls else ()))
            logins = {user: acl.login(user) for user in process_users(scenario)} if acl else None
            spawner = ForkLauncher if forking_supported() else ProcessLauncher
            launcher = (
                spawner(self.connect or reachable_from_here(self.listen), options.wait, extra_args=extra, logins=logins)
                if self.agents_here
                else NoLauncher()
            )
            if scenario.ros2_adapter and isinstance(launcher, ProcessLauncher):  # the ROS 2 adapter (docs/ros2.md)
                launcher.adapter = "plant" if scenario.plant.kind == "ros2" else "out"
            stop = self.stop
            install_stop_signals(stop)
            where = f"{self.mode} on {', '.join(self.listen or self.connect)}"
            if router:
                where += ", access control from the graph" if acl else ", no access control"
            work = stack.enter_context(self.folder)
            with ZenohBus.open(conf, options.wait, "for the orchestrator ", stopped=stop.__bool__) as bus:
                orchestrator = Orchestrator(
                    scenario,
                    work,
                    bus,
                    launcher,
                    self.run_id,
                    stop,
                    wait=options.wait,
                    figures=options.figures,
                    where=where,
                    age=self.age,
                    mcap=None if options.mcap else False,
                    live=start_live(stack, options.live, scenario.robots.count),
                )
                summary = orchestrator.run()
                bus.close(timeout=STOP_CLOSE_S if self.stopped_by_user else CLOSE_WITHIN_S)
                return summary


PRIVATE_ACL_PREFIX = "zenfdi-acl-"


def private_acl(stack: contextlib.ExitStack, scenario: Scenario, run_id: str) -> AclFolder:
    """The embedded default's access control: fresh passwords, in a private folder gone with the run
    (claimed while it runs: the next run removes the folder of one that crashed, saying so)."""
    remove_abandoned(PRIVATE_ACL_PREFIX, "the private credentials folder")
    folder, claim = private_folder(PRIVATE_ACL_PREFIX)
    stack.callback(shutil.rmtree, folder, ignore_errors=True)
    stack.callback(claim.release)
    acl = write_acl(folder, scenario, run_id, Mesh())
    log.info(
        "access control on (--no-acl turns it off); zenfdi inject needs --credentials %s "
        "(removed at the end of the run)",
        acl.credentials(INJECT),
    )
    return acl


def given_acl(folder: str | None, scenario: Scenario) -> AclFolder | None:
    """The deployment's access-control folder ``--acl DIR``, checked against the scenario."""
    if not folder:
        return None
    acl = read_acl(Path(folder))
    if acl.robots != scenario.robots.count:
        raise RunError(f"--acl: expected a folder made for {scenario.robots.count} robots but found {acl.robots}")
    return acl
