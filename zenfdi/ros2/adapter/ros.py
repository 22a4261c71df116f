"""The adapter's face on the ROS 2 side: one node, its publishers and subscriptions, each announced by
its liveliness token and put on the bus as rmw_zenoh does (:mod:`zenfdi.ros2`)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from zenfdi.bus import AliveToken, Bus, Handler, Listener
from zenfdi.ros2 import attachment
from zenfdi.ros2.graph import ROS_DEFAULT_QOS, Entity, Kind, Qos, Topic, node_entity
from zenfdi.ros2.topics import data_key, dds_type_name, type_hash


@dataclass
class RosPublisher:
    """One publisher: its data key, entity (token, GID) and sequence number (the first sample is 1)."""

    bus: Bus
    key: str
    entity: Entity
    gid: bytes
    sequence: int = 0

    def publish(self, payload: bytes, now: float | None = None) -> None:
        """Put ``payload`` (CDR) with the attachment: the next sequence number, the source time ``now``
        (wall s, default the clock now), the GID."""
        self.sequence += 1
        stamp = time.time_ns() if now is None else round(now * 1e9)
        self.bus.publish_attached(self.key, payload, attachment.encode(self.sequence, stamp, self.gid))


class RosNode:
    """A ROS 2 node named ``name`` in ``namespace`` of ``domain``, on ``bus`` (whose session id names it).

    Entity ids count from 1 after the node's (0), in the order the endpoints are made, as in an rmw
    context; every token is declared at once and undeclared by :meth:`close`."""

    def __init__(self, bus: Bus, domain: int, namespace: str, name: str) -> None:
        self.bus, self.domain = bus, domain
        self.entity = node_entity(domain, bus.session_id(), 0, namespace, name)
        self._lock = threading.Lock()
        self._next_id = 1
        self._tokens: list[AliveToken] = [bus.declare_alive(self.entity.token())]
        self._listeners: list[Listener] = []
        self.publishers: list[RosPublisher] = []

    def _endpoint(self, kind: Kind, topic: str, type_name: str, qos: Qos) -> tuple[Entity, str]:
        with self._lock:
            entity_id, self._next_id = self._next_id, self._next_id + 1
        described = Topic(topic, dds_type_name(type_name), type_hash(type_name), qos)
        entity = self.entity.with_topic(kind, entity_id, described)
        return entity, data_key(self.domain, topic, type_name)

    def publisher(self, topic: str, type_name: str, qos: Qos = ROS_DEFAULT_QOS) -> RosPublisher:
        entity, key = self._endpoint(Kind.PUBLISHER, topic, type_name, qos)
        self.bus.advertise(key)
        self._tokens.append(self.bus.declare_alive(entity.token()))
        publisher = RosPublisher(self.bus, key, entity, entity.gid())
        self.publishers.append(publisher)
        return publisher

    def subscription(self, topic: str, type_name: str, handler: Handler, qos: Qos = ROS_DEFAULT_QOS) -> Entity:
        """Call ``handler(key, payload, attachment, received)`` with every sample of the topic."""
        entity, key = self._endpoint(Kind.SUBSCRIPTION, topic, type_name, qos)
        self._listeners.append(self.bus.listen(key, handler))
        self._tokens.append(self.bus.declare_alive(entity.token()))
        return entity

    def tokens(self) -> list[str]:
        """The key expressions of the node's tokens (node first), for grants and docs."""
        return [self.entity.token(), *(p.entity.token() for p in self.publishers)]

    def close(self) -> None:
        for listener in self._listeners:
            listener.undeclare()
        for token in reversed(self._tokens):
            token.undeclare()
        self._listeners, self._tokens = [], []
