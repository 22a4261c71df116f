"""A model of how Zenoh 1.10.2 applies an ``access_control`` section, to check generated policies
without a router (the live tests check the same against real ones).

- default deny; a message of a subject passes when one of its allow rules lists the message type and
  flow and has a key expression that *includes* the message's key expression;
- a subject is matched here by user name only (certificates, zids and interfaces are the live tests');
- what each bus operation needs, from the router's point of view (verified on the development
  machine, see docs/zenoh.md): :func:`needs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from zenfdi.wire.keys import key_matches


def includes(outer: str, inner: str) -> bool:
    """Every key that ``inner`` matches, ``outer`` matches too (``*``, ``**``; ``@`` chunks verbatim)."""
    return _includes(outer.split("/"), inner.split("/"))


def _includes(outer: list[str], inner: list[str]) -> bool:
    if not outer:
        return not inner
    head = outer[0]
    if head == "**":
        return _includes(outer[1:], inner) or (
            bool(inner) and not inner[0].startswith("@") and _includes(outer, inner[1:])
        )
    if not inner or inner[0] == "**":
        return False
    if head == "*":
        return not inner[0].startswith("@") and _includes(outer[1:], inner[1:])
    return head == inner[0] and _includes(outer[1:], inner[1:])


@dataclass(frozen=True)
class Check:
    user: str
    message: str
    flow: str
    key: str


def matching_rule(acl: dict[str, Any], check: Check) -> tuple[str, str] | None:
    """The (rule id, key expression) that lets ``check`` through, or None when it is denied."""
    subjects = {s["id"] for s in acl["subjects"] if check.user in s.get("usernames", [])}
    granted = {rule for policy in acl["policies"] if subjects & set(policy["subjects"]) for rule in policy["rules"]}
    for rule in acl["rules"]:
        if rule["id"] not in granted or check.message not in rule["messages"] or check.flow not in rule["flows"]:
            continue
        for expr in rule["key_exprs"]:
            if includes(expr, check.key):
                assert rule["permission"] == "allow"
                return rule["id"], expr
    assert acl["default_permission"] == "deny"
    return None


def needs(operations: dict[str, set[tuple[str, str]]], user: str, op: str, key: str) -> list[Check]:
    """What the router must let through for ``user``'s ``op`` on ``key`` to work, given what every
    user does (``operations``: user -> {(op, key)}) — the other ends of a publication, a query, a token."""

    def others(kind: str) -> list[tuple[str, str]]:
        return [(u, k) for u, ops in operations.items() if u != user for o, k in ops if o == kind]

    if op == "subscribe":
        return [Check(user, "declare_subscriber", "ingress", key)]
    if op == "publish":
        out = [Check(user, "put", "ingress", key)]
        for other, expr in others("subscribe"):
            if key_matches(expr, key):
                out += [Check(user, "declare_subscriber", "egress", expr), Check(other, "put", "egress", key)]
        return out
    if op == "fetch":
        out = [Check(user, "query", "ingress", key), Check(user, "reply", "egress", key)]
        for other, expr in others("answer"):
            if key_matches(expr, key):
                out += [Check(other, "query", "egress", key), Check(other, "reply", "ingress", key)]
        return out
    if op == "answer":
        return [Check(user, "declare_queryable", "ingress", key)]
    if op == "alive":
        out = [Check(user, "liveliness_token", "ingress", key)]
        for other, expr in others("watch"):
            if key_matches(expr, key):
                out.append(Check(other, "liveliness_token", "egress", key))
        return out
    if op == "watch":
        return [
            Check(user, "declare_liveliness_subscriber", "ingress", key),
            Check(user, "liveliness_query", "ingress", key),
        ]
    raise ValueError(op)
