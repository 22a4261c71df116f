"""Access control generated from the scenario's graph: the Zenoh ``access_control`` of a run's
routers, the users of its processes and their fresh passwords. Pure: no file, no bus, no zenoh.

Every process is a client of a router and authenticates as itself (usrpwd): ``robot-<i>``,
``plant``, ``orchestrator`` (when it is a client, not the router itself), ``inject``, and
``router-<name>`` for a router that connects to another. What each may do is listed once, as key
expressions from :mod:`zenfdi.wire.keys` (:func:`process_grants`), and turned into Zenoh rules by
:func:`router_access`. How Zenoh 1.10.2 applies them (verified on the development machine, see
docs/zenoh.md):

- ``default_permission: deny``; a message passes when an allow rule of its subject has a key
  expression that *includes* the message's key expression, so a subscriber declared on
  ``alarm/*`` needs a rule on ``alarm/*``, not one per robot;
- a publisher learns of subscribers only through an *egress* ``declare_subscriber`` on the
  subscriber's own key expression; without it the client never sends anything;
- ``**`` never matches a chunk that starts with ``@``: control and liveliness keys are listed apart;
- the router's own session (the embedded orchestrator) is not policed, it is not a transport.

Routers on several hosts form a star: the first router of a :class:`Mesh` is the hub (the
orchestrator's side), the others connect to it. The hub identifies an edge router by its user name
(usrpwd authenticates the connecting side); an edge identifies the hub by the common name of the
hub's TLS certificate when the link runs over TLS, else by the hub's Zenoh id, which an authenticated
client could claim while the hub is away (see README, Security).
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from zenfdi.bus.connection import Login
from zenfdi.errors import RunError
from zenfdi.scenario import Scenario
from zenfdi.scenario.recovery import two_way
from zenfdi.wire.keys import Keys, key_matches

PLANT = "plant"
ROS2 = "ros2"  # the ROS 2 adapter
ORCHESTRATOR = "orchestrator"
INJECT = "inject"
DEFAULT_ROUTER = "main"
TlsMode = Literal["none", "link", "mutual"]
TLS_MODES: tuple[TlsMode, ...] = ("none", "link", "mutual")
LINK_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
PASSWORD_BYTES = 24  # -> 32 URL-safe characters, never a ':' (the dictionary's separator)


def robot_user(robot: int) -> str:
    return f"robot-{robot}"


def router_user(name: str) -> str:
    return f"router-{name}"


def parse_login(text: str, where: str) -> Login:
    """``user:password`` (what a credentials file or the environment variable holds)."""
    user, sep, password = text.strip().partition(":")
    if not sep or not user or not password or "\n" in password:
        found = "nothing" if not text.strip() else "something else (not shown: it may be a secret)"
        raise RunError(f"{where}: expected one line user:password but found {found}")
    return Login(user, password)


@dataclass(frozen=True)
class Grants:
    """What one process does on the bus, as key expressions (exact keys or the wildcards it declares)."""

    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    queries: tuple[str, ...] = ()  # keys it sends queries on (get)
    answers: tuple[str, ...] = ()  # queryables it declares
    tokens: tuple[str, ...] = ()  # liveliness tokens it declares
    watches: tuple[str, ...] = ()  # liveliness key expressions it subscribes to or queries
    heard_outside: tuple[str, ...] = ()  # subscriptions of peers outside the run it publishes to (ROS 2 nodes)


def process_grants(scenario: Scenario, keys: Keys) -> dict[str, Grants]:
    """Every process of the run by user name, and what it may do: nothing more."""
    count = scenario.robots.count
    robots = range(1, count + 1)
    out: dict[str, Grants] = {}
    votes = scenario.accommodation.mode != "none"  # the vote books flow on the arcs the Y flow on
    arcs = scenario.listened_arcs()
    for i in robots:
        neighbours = scenario.in_neighbours(i)
        out[robot_user(i)] = Grants(
            publishes=(
                *(keys.y(i), keys.cmd(i), keys.alarm(i), keys.link_alarm(i), keys.telemetry(i), keys.stats(i)),
                *((keys.votes(i),) if votes else ()),
                *recovery_publishes(scenario, keys, i, arcs),
            ),
            subscribes=(
                *(keys.y(j) for j in neighbours),
                *(keys.pose(i), keys.controls),
                *(tuple(keys.votes(j) for j in neighbours) if votes else ()),
                *recovery_subscribes(scenario, keys, i, arcs),
            ),
            queries=(keys.scenario,),
            tokens=(keys.alive_agent(i),),
            watches=(keys.alive_orchestrator,),
        )
    out[PLANT] = Grants(
        publishes=(*(keys.pose(i) for i in robots), keys.plant_telemetry, keys.plant_events, keys.plant_stats),
        subscribes=(*(keys.cmd(i) for i in robots), keys.controls),
        queries=(keys.scenario,),
        tokens=(keys.alive_plant,),
        watches=(keys.alive_orchestrator,),
    )
    out[ORCHESTRATOR] = Grants(
        publishes=(keys.start, keys.stop, keys.fault_control, keys.link_control),
        subscribes=(
            keys.alarms,
            keys.link_alarms,
            keys.telemetries,
            keys.all_stats,
            keys.plant_telemetry,
            keys.plant_events,
            keys.plant_stats,
        ),
        answers=(keys.scenario, keys.inject),
        tokens=(keys.alive_orchestrator,),
        watches=(keys.alive_any,),
    )
    out[INJECT] = Grants(queries=(keys.inject,))
    if scenario.ros2_adapter:
        out[ROS2] = adapter_grants(scenario, keys, out[PLANT])
    return out


def adapter_grants(scenario: Scenario, keys: Keys, plant: Grants) -> Grants:
    """The ROS 2 adapter's: the run's controls, every robot's telemetry and alarms (its out side), the
    plant's own grants with a ``ros2`` plant (it takes the plant's place), and its ROS 2 keys when the
    ROS 2 side shares the run's router (it learns of ROS 2 subscribers on its publishers' keys)."""
    from zenfdi.ros2.grants import ros_keys

    robots = range(1, scenario.robots.count + 1)
    publishes: list[str] = []
    subscribes: list[str] = [keys.controls]
    tokens = [keys.alive_ros2]
    if scenario.plant.kind == "ros2":
        publishes += plant.publishes
        subscribes += [k for k in plant.subscribes if k != keys.controls]
        tokens.append(keys.alive_plant)
    if scenario.ros2.publish:
        subscribes += [*(keys.telemetry(i) for i in robots), *(keys.alarm(i) for i in robots)]
    ros = ros_keys(scenario)
    return Grants(
        publishes=(*publishes, *ros.publishes),
        subscribes=(*subscribes, *ros.subscribes),
        queries=(keys.scenario,),
        tokens=(*tokens, *ros.tokens),
        watches=(keys.alive_orchestrator,),
        heard_outside=ros.publishes,
    )


def recovery_publishes(scenario: Scenario, keys: Keys, robot: int, arcs: list[tuple[int, int]]) -> tuple[str, ...]:
    """With recovery (docs/recovery.md): the requests ``robot`` sends its in-neighbours, on keys that
    name it (so no robot can ask in another's name), and the Y it sends again to its out-neighbours;
    only on one-way arcs: on an arc both ways they ride the Y themselves (``two_way``)."""
    if not scenario.agents.recovery.enabled:
        return ()
    single = [(j, i) for j, i in arcs if not two_way(arcs, j, i)]
    asks = tuple(keys.recovery_request(j, robot) for j, i in single if i == robot)
    return asks + tuple(keys.recovered(robot, i) for j, i in single if j == robot)


def recovery_subscribes(scenario: Scenario, keys: Keys, robot: int, arcs: list[tuple[int, int]]) -> tuple[str, ...]:
    """With recovery: the requests of ``robot``'s out-neighbours, and the Y its in-neighbours send it
    again, on one-way arcs only."""
    if not scenario.agents.recovery.enabled:
        return ()
    single = [(j, i) for j, i in arcs if not two_way(arcs, j, i)]
    asked = tuple(keys.recovery_request(robot, i) for j, i in single if j == robot)
    return asked + tuple(keys.recovered(j, robot) for j, i in single if i == robot)


@dataclass(frozen=True)
class Mesh:
    """The routers of a deployment: ``routers[0]`` is the hub, every other one connects to it."""

    routers: tuple[str, ...] = (DEFAULT_ROUTER,)
    tls: TlsMode = "none"  # link: router links over TLS; mutual: every process presents a certificate
    hub_zid: str | None = None  # the hub's Zenoh id, by which edges know it when the link is not TLS

    def __post_init__(self) -> None:
        if not self.routers or len(set(self.routers)) != len(self.routers):
            raise RunError(f"routers: expected distinct names, the hub first, but found {list(self.routers)}")
        for name in self.routers:
            if not name.replace("-", "").isalnum() or not name.isascii():
                raise RunError(f"router name: expected letters, digits and '-' but found {name!r}")
        if self.tls not in TLS_MODES:
            raise RunError(f"tls: expected one of {', '.join(TLS_MODES)} but found {self.tls!r}")

    @property
    def hub(self) -> str:
        return self.routers[0]

    @property
    def edges(self) -> tuple[str, ...]:
        return self.routers[1:]

    def check_router(self, name: str) -> str:
        if name not in self.routers:
            raise RunError(
                f"--name: expected a router of the deployment ({', '.join(self.routers)}) but found {name!r}"
            )
        return name


def new_zid() -> str:
    """A random Zenoh id: 32 hex digits, the first not 0 (Zenoh refuses leading zeros)."""
    return f"{1 + secrets.randbelow(15):x}{secrets.token_hex(16)[1:]}"


def process_users(scenario: Scenario) -> list[str]:
    """The user of every process a run may have."""
    adapter = [ROS2] if scenario.ros2_adapter else []
    return [*(robot_user(i) for i in range(1, scenario.robots.count + 1)), PLANT, ORCHESTRATOR, INJECT, *adapter]


def users(scenario: Scenario, mesh: Mesh) -> list[str]:
    """Every user of the deployment: the processes, then one per router that connects to another."""
    return [*process_users(scenario), *(router_user(name) for name in mesh.edges)]


def new_logins(names: list[str]) -> dict[str, Login]:
    """A fresh random password per user."""
    return {name: Login(name, secrets.token_urlsafe(PASSWORD_BYTES)) for name in names}


def dictionary(logins: dict[str, Login]) -> str:
    """The router's usrpwd dictionary: one ``user:password`` per line."""
    return "".join(f"{login.line()}\n" for login in logins.values())


def _rule(
    rule_id: str, messages: tuple[str, ...], flows: tuple[str, ...], key_exprs: tuple[str, ...] | list[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": list(flows),
        "permission": "allow",
        "key_exprs": sorted(set(key_exprs)),
    }


def is_wild(key_expr: str) -> bool:
    return "*" in key_expr or "$" in key_expr


def reaching(publishes: tuple[str, ...]) -> Callable[[str], bool]:
    """Whether a subscription's key expression matches any of ``publishes``: a set look-up for plain
    keys (a plain key matches only itself), the matcher for wildcards (O(N) rather than O(N²) per run)."""
    plain = frozenset(p for p in publishes if not is_wild(p))
    wild = [p for p in publishes if is_wild(p)]
    known: dict[str, bool] = {}  # every agent subscribes to the same wildcards (the controls)

    def reaches(expr: str) -> bool:
        if expr in plain:
            return True
        if expr not in known:
            candidates = [*plain, *wild] if is_wild(expr) else wild
            known[expr] = any(key_matches(expr, p) for p in candidates)
        return known[expr]

    return reaches


def process_rules(user: str, grants: Grants, others: list[Grants]) -> list[dict[str, Any]]:
    """The allow rules of one process; ``others``: what the other processes do (whose subscribers it publishes to)."""
    reaches = reaching(grants.publishes)
    heard_by = [s for other in others for s in other.subscribes if reaches(s)] + list(grants.heard_outside)
    table: list[tuple[str, tuple[str, ...], str, tuple[str, ...] | list[str]]] = [
        ("put", ("put",), "ingress", grants.publishes),
        ("learn-subscribers", ("declare_subscriber",), "egress", heard_by),
        ("subscribe", ("declare_subscriber",), "ingress", grants.subscribes),
        ("receive", ("put",), "egress", grants.subscribes),
        ("query", ("query",), "ingress", grants.queries),
        ("get-replies", ("reply",), "egress", grants.queries),
        ("answer", ("declare_queryable", "reply"), "ingress", grants.answers),
        ("be-asked", ("query",), "egress", grants.answers),
        ("token", ("liveliness_token",), "ingress", grants.tokens),
        ("watch", ("declare_liveliness_subscriber", "liveliness_query"), "ingress", grants.watches),
        ("see-tokens", ("liveliness_token",), "egress", grants.watches),
    ]
    return [_rule(f"{user}:{name}", messages, (flow,), exprs) for name, messages, flow, exprs in table if exprs]


def router_access(scenario: Scenario, keys: Keys, mesh: Mesh, router: str) -> dict[str, Any]:
    """The ``access_control`` section of router ``router``'s config."""
    mesh.check_router(router)
    grants = process_grants(scenario, keys)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for user, granted in grants.items():
        own = process_rules(user, granted, [g for name, g in grants.items() if name != user])
        subject: dict[str, Any] = {"id": user, "usernames": [user]}
        if mesh.tls == "mutual":
            subject["cert_common_names"] = [user]  # both the password and the certificate
        rules += own
        subjects.append(subject)
        policies.append({"id": user, "rules": [r["id"] for r in own], "subjects": [user]})
    links = _link_subjects(mesh, router)
    if links:
        rules.append(_rule("router-link", LINK_MESSAGES, ("ingress", "egress"), keys.everything))
        subjects += links
        policies.append({"id": "router-link", "rules": ["router-link"], "subjects": [s["id"] for s in links]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _link_subjects(mesh: Mesh, router: str) -> list[dict[str, Any]]:
    """Who is, from ``router``'s side, the other end of a router link."""
    if router == mesh.hub:
        out = []
        for edge in mesh.edges:
            subject: dict[str, Any] = {"id": router_user(edge), "usernames": [router_user(edge)]}
            if mesh.tls == "mutual":
                subject["cert_common_names"] = [router_user(edge)]
            out.append(subject)
        return out
    # the edge connects: usrpwd shows it no user name for the hub
    hub = router_user(mesh.hub)
    if mesh.tls == "none":
        if not mesh.hub_zid:
            raise RunError("mesh: expected the hub's Zenoh id (a mesh without TLS knows the hub by it) but found none")
        return [{"id": hub, "zids": [mesh.hub_zid]}]
    return [{"id": hub, "cert_common_names": [hub]}]


def router_config(scenario: Scenario, keys: Keys, mesh: Mesh, router: str, users_file: str) -> dict[str, Any]:
    """A whole Zenoh router config (what ``zenfdi router`` loads, and what a zenohd could use): its
    id when it is the hub, scouting off, the usrpwd dictionary, mutual TLS if asked, access control."""
    config: dict[str, Any] = {"mode": "router"}
    if router == mesh.hub and mesh.hub_zid:
        config["id"] = mesh.hub_zid
    config["scouting"] = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    transport: dict[str, Any] = {"auth": {"usrpwd": {"dictionary_file": users_file}}}
    if mesh.tls == "mutual":
        transport["link"] = {"tls": {"enable_mtls": True}}
    config["transport"] = transport
    config["access_control"] = router_access(scenario, keys, mesh, router)
    return config
