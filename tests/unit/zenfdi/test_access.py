"""Access control generated from the graph: it lets through exactly what honest processes do on the
bus, and none of what the issue's attacker tries. Checked here on a model of Zenoh's rules
(tests/support/acl_model.py); tests/live/test_acl_live.py and tests/live/test_multihost.py check real routers."""

from __future__ import annotations

import stat
import threading
import time
from collections import defaultdict
from collections.abc import Callable

import pytest

from tests.conftest import scenario_variant
from tests.support.acl_model import Check, includes, matching_rule, needs
from tests.support.threads import ThreadLauncher
from zenfdi.access import (
    INJECT,
    ORCHESTRATOR,
    PLANT,
    Mesh,
    process_grants,
    reaching,
    robot_user,
    router_access,
    router_user,
)
from zenfdi.bus.connection import Login
from zenfdi.bus.memory import MemoryBus
from zenfdi.deployment import (
    CREDENTIALS_ENV,
    child_environment,
    login_for,
    read_acl,
    read_login,
    write_acl,
)
from zenfdi.errors import RunError
from zenfdi.orchestrator.run.orchestrator import Orchestrator
from zenfdi.shell import StopFlag
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys, key_matches

RUN = "audit"
KEYS = Keys(RUN)
# a small box and a big fault (as tests/unit/orchestrator/run/test_orchestrator.py), and a switching arc 3 -> 1
# on top of the ring
AUDITED = {
    "robots__placement__size": [0.1, 0.1],
    "duration": 3.0,
    "faults": [{"robot": 3, "kind": "additive", "vector": [3.0, 3.0], "start": 1.0}],
    "network__switching": [{"arc": [3, 1], "present": [[0.5, 1.5]]}],
}


class AuditedBus:
    """A view of a shared memory bus that records, per user, every operation and its key."""

    def __init__(self, inner: MemoryBus, user: str, log: dict[str, set[tuple[str, str]]]) -> None:
        self.inner, self.user, self.log = inner, user, log

    def _note(self, op: str, key: str) -> None:
        self.log[self.user].add((op, key))

    def advertise(self, key: str, must_arrive: bool = False) -> None:
        self._note("publish", key)
        self.inner.advertise(key, must_arrive)

    def publish(self, key: str, payload: bytes) -> None:
        self._note("publish", key)
        self.inner.publish(key, payload)

    def subscribe(self, key_expr: str, depth: int = 64, stamped: bool = True):
        self._note("subscribe", key_expr)
        return self.inner.subscribe(key_expr, depth, stamped)

    def declare_alive(self, key: str):
        self._note("alive", key)
        return self.inner.declare_alive(key)

    def watch_alive(self, key_expr: str):
        self._note("watch", key_expr)
        return self.inner.watch_alive(key_expr)

    def fetch(self, key: str, timeout: float, payload: bytes | None = None) -> bytes | None:
        self._note("fetch", key)
        return self.inner.fetch(key, timeout, payload)

    def answer(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        self._note("answer", key)
        self.inner.answer(key, handler)

    def handle(self, key_expr: str, handler) -> None:
        self._note("subscribe", key_expr)
        self.inner.handle(key_expr, handler)

    def close(self) -> None:
        self.inner.close()


def user_of(role: str) -> str:
    return robot_user(int(role.split("-")[1])) if role.startswith("agent-") else role


RECOVERING = {"agents__reception": "fixed_lag", "agents__recovery": {"enabled": True}}  # docs/recovery.md


@pytest.fixture(scope="module", params=["plain", "recovery"])
def audited_run(tmp_path_factory, request: pytest.FixtureRequest) -> tuple[dict[str, set[tuple[str, str]]], object]:
    """A whole run on the memory bus, every process (and an injector) on its own audited view of it;
    with recovery, every robot also asks its in-neighbours and serves its out-neighbours."""
    log: dict[str, set[tuple[str, str]]] = defaultdict(set)
    bus = MemoryBus(clock=time.time)
    variant = request.param
    scenario = scenario_variant(**AUDITED, **(RECOVERING if variant == "recovery" else {}))
    launcher = ThreadLauncher(bus, bus_for=lambda role: AuditedBus(bus, user_of(role), log))
    orchestrator = Orchestrator(
        scenario,
        tmp_path_factory.mktemp("audit"),
        AuditedBus(bus, ORCHESTRATOR, log),
        launcher,
        RUN,
        StopFlag(),
        wait=10.0,
        figures=False,
    )
    injector = AuditedBus(bus, INJECT, log)

    def inject() -> None:  # once the run has started: a fault and a link change, as zenfdi inject sends them
        while orchestrator.run_time() is None or orchestrator.run_time() < 0.5:
            time.sleep(0.01)
        for change in (
            msg.InjectRequest(action="fault", entry={"robot": 2, "kind": "stop"}),
            msg.InjectRequest(action="link", entry={"from": 1, "to": 2, "loss": 0.1}),
        ):
            answer = msg.decode(
                msg.InjectAnswer, injector.fetch(KEYS.inject, 1.0, msg.encode(change)), msg.Expect.process(0)
            )
            assert answer.ok, answer.message

    thread = threading.Thread(target=inject, daemon=True)
    thread.start()
    summary = orchestrator.run()
    thread.join(timeout=10)
    assert summary.faults[0].detected_by_all and len(summary.faults) == 2  # the run did its job
    return dict(log), scenario


def test_the_policy_lets_through_every_operation_of_honest_processes_and_no_rule_is_unused(audited_run):
    log, scenario = audited_run
    assert set(log) == {*(robot_user(i) for i in range(1, 6)), PLANT, ORCHESTRATOR, INJECT}
    # the orchestrator as a client of the router (compose, several hosts): the strictest case
    acl = router_access(scenario, KEYS, Mesh(), "main")
    used: set[tuple[str, str]] = set()
    for user, operations in log.items():
        for op, key in sorted(operations):
            for check in needs(log, user, op, key):
                rule = matching_rule(acl, check)
                assert rule is not None, f"{user} {op} {key}: the router would deny {check}"
                used.add(rule)
    unused = {
        (rule["id"], expr) for rule in acl["rules"] for expr in rule["key_exprs"] if (rule["id"], expr) not in used
    }
    assert not unused, f"rules no honest process needs: {sorted(unused)}"


def test_agents_are_granted_the_y_of_their_in_neighbours_and_switching_arcs_only(audited_run):
    log, scenario = audited_run
    grants = process_grants(scenario, KEYS)
    for robot in range(1, 6):
        heard = {key for key in grants[robot_user(robot)].subscribes if key.endswith("/y")}
        assert heard == {KEYS.y(j) for j in scenario.in_neighbours(robot)}
        assert {k for op, k in log[robot_user(robot)] if op == "subscribe" and k.endswith("/y")} == heard
    assert KEYS.y(3) in grants[robot_user(1)].subscribes  # the switching arc 3 -> 1


def denied(acl: dict, user: str, message: str, flow: str, key: str) -> bool:
    return matching_rule(acl, Check(user, message, flow, key)) is None


def test_the_attacks_of_the_issue_are_denied_and_their_controls_are_not():
    scenario = scenario_variant()  # arcs 1->2, 2->3, 3->4, 4->5, 5->1, 4->2: robot 3 hears robot 2 only
    acl = router_access(scenario, KEYS, Mesh(), "main")
    me = robot_user(3)
    assert not denied(acl, me, "declare_subscriber", "ingress", KEYS.y(2))  # the control: its in-neighbour
    for expr in (KEYS.y(1), f"{KEYS.root}/robot/*/y", f"{KEYS.root}/**", "**", KEYS.pose(1), KEYS.alarms):
        assert denied(acl, me, "declare_subscriber", "ingress", expr), expr
        assert denied(acl, me, "put", "egress", expr.replace("*", "1")), expr
    assert not denied(acl, me, "put", "ingress", KEYS.y(3))
    for key in (KEYS.y(1), KEYS.cmd(1), KEYS.pose(3), KEYS.alarm(1), KEYS.start, KEYS.stop, KEYS.fault_control):
        assert denied(acl, me, "put", "ingress", key), key
    assert denied(acl, me, "query", "ingress", KEYS.inject) and not denied(acl, INJECT, "query", "ingress", KEYS.inject)
    assert denied(acl, me, "declare_queryable", "ingress", KEYS.scenario)  # no spoofed scenario
    assert denied(acl, me, "liveliness_token", "ingress", KEYS.alive_agent(1))
    assert denied(acl, me, "declare_liveliness_subscriber", "ingress", KEYS.alive_any)
    assert denied(acl, PLANT, "put", "ingress", KEYS.cmd(1)) and denied(acl, INJECT, "put", "ingress", KEYS.stop)
    assert denied(acl, "someone", "put", "ingress", KEYS.y(1))  # a user the policy does not know


def test_a_mesh_knows_its_router_links_and_lets_every_key_of_the_run_cross_them():
    scenario = scenario_variant()
    every_key = {k for g in process_grants(scenario, KEYS).values() for field in vars(g).values() for k in field}
    for tls in ("none", "link", "mutual"):
        mesh = Mesh(("a", "b", "c"), tls, "1234abcd" * 4)
        hub, edge = router_access(scenario, KEYS, mesh, "a"), router_access(scenario, KEYS, mesh, "b")
        hub_links = [s for s in hub["subjects"] if s["id"].startswith("router-")]
        assert [s["usernames"] for s in hub_links] == [[router_user("b")], [router_user("c")]]
        (edge_link,) = [s for s in edge["subjects"] if s["id"].startswith("router-")]
        assert edge_link == (
            {"id": "router-a", "zids": [mesh.hub_zid]}
            if tls == "none"
            else {"id": "router-a", "cert_common_names": ["router-a"]}
        )
        for acl in (hub, edge):
            (link,) = [r for r in acl["rules"] if r["id"] == "router-link"]
            assert set(link["flows"]) == {"ingress", "egress"}
            assert all(any(includes(e, k) for e in link["key_exprs"]) for k in every_key)
            robots = [s for s in acl["subjects"] if s["id"].startswith("robot-")]
            assert all(s.get("cert_common_names") == (s["usernames"] if tls == "mutual" else None) for s in robots)
    with pytest.raises(RunError, match="hub's Zenoh id"):
        router_access(scenario, KEYS, Mesh(("a", "b")), "b")
    with pytest.raises(RunError, match="expected a router of the deployment"):
        router_access(scenario, KEYS, Mesh(("a", "b")), "z")


def test_the_acl_folder_is_private_fresh_and_loads_in_zenoh(tmp_path):
    import zenoh

    scenario = scenario_variant()
    first = write_acl(tmp_path / "one", scenario, "r1", Mesh(("a", "b"), "mutual"))
    second = write_acl(tmp_path / "two", scenario, "r1", Mesh(("a", "b"), "mutual"))
    assert stat.S_IMODE(first.path.stat().st_mode) == 0o700
    secrets = [first.users_file, *(first.path / "credentials").iterdir()]
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in secrets)
    names = {p.name for p in (first.path / "credentials").iterdir()}
    assert names == {*(robot_user(i) for i in range(1, 6)), PLANT, ORCHESTRATOR, INJECT, router_user("b")}
    dictionary = dict(line.split(":", 1) for line in first.users_file.read_text().splitlines())
    assert all(first.login(name).password == dictionary[name] for name in names)
    other = dict(line.split(":", 1) for line in second.users_file.read_text().splitlines())
    assert not set(dictionary.values()) & set(other.values())  # fresh per deployment
    assert read_acl(first.path) == first
    for name in ("a", "b"):
        zenoh.Config.from_file(str(first.router_config(name)))  # Zenoh's own parser accepts what we write
    with pytest.raises(RunError, match="expected the credentials of robot-2 but found those of robot-1"):
        read_login(first.credentials(robot_user(1)), robot_user(2))
    with pytest.raises(RunError, match="uses mutual TLS"):
        first.check_tls(None)  # a router of a mutual deployment without its certificate would deny everyone
    assert {p.name for p in write_acl(first.path, scenario, "r1", Mesh()).path.glob("credentials/*")} == names - {
        router_user("b")
    }  # made again for one router: the other router's credentials are gone
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(RunError, match="expected an empty folder"):
        write_acl(tmp_path / "other", scenario, "r1", Mesh())


def test_credentials_travel_in_the_environment_to_their_process_only():
    login = Login("robot-3", "s3cret")
    assert "s3cret" not in repr(login)
    child = child_environment({"PATH": "/bin", CREDENTIALS_ENV: "robot-1:other"}, login)
    assert child == {"PATH": "/bin", CREDENTIALS_ENV: "robot-3:s3cret"}
    assert CREDENTIALS_ENV not in child_environment({CREDENTIALS_ENV: "robot-1:other"}, None)
    environ = dict(child)
    assert login_for("robot-3", None, environ) == login
    assert CREDENTIALS_ENV not in environ  # taken out: nothing the process starts inherits it
    assert login_for("robot-3", None, {}) is None
    with pytest.raises(RunError, match="expected the credentials of robot-2 but found those of robot-3"):
        login_for("robot-2", None, dict(child))
    with pytest.raises(RunError, match="expected one line user:password"):
        login_for("robot-2", None, {CREDENTIALS_ENV: "no separator"})


def test_a_credentials_file_readable_by_others_is_used_with_a_warning(tmp_path, caplog):
    path = tmp_path / "robot-1"
    path.write_text("robot-1:pw\n")
    path.chmod(0o644)
    with caplog.at_level("WARNING", logger="zenfdi"):
        assert read_login(path, "robot-1") == Login("robot-1", "pw")
    assert "can be read by other users" in caplog.text


def test_the_fast_subscriber_match_is_the_matcher_on_every_pair():
    grants = process_grants(scenario_variant(), KEYS)
    exprs = {e for g in grants.values() for e in (*g.subscribes, *g.publishes, *g.watches)}
    exprs |= {f"{KEYS.root}/**", f"{KEYS.root}/robot/*/y", f"{KEYS.root}/robot/1/*", "other/**"}
    publish_sets = [g.publishes for g in grants.values()] + [(f"{KEYS.root}/robot/*/y", KEYS.y(1))]
    for publishes in publish_sets:
        reaches = reaching(publishes)
        for expr in exprs:
            assert reaches(expr) == any(key_matches(expr, p) for p in publishes), (expr, publishes)
