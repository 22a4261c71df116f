"""The ROS 2 graph as rmw_zenoh announces it: one liveliness token per node, publisher and
subscription, whose key expression says what the entity is (``ros2 topic list`` reads them).

A token (rmw_zenoh's ``liveliness::Entity``) is the chunks

    @ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<namespace>/<node>

and, for a publisher (``MP``) or subscription (``MS``), four more:

    .../<topic>/<DDS type name>/<type hash>/<qos>

``zid`` is the Zenoh session id as Zenoh prints it, ``nid`` the node's number in its context and
``id`` the entity's (a node's ``id`` is its ``nid``); names are *mangled*: every ``/`` becomes ``%``
(the root namespace and enclave ``/`` are ``%``, topic ``/a/b`` is ``%a%b``). Later versions append
chunks after the QoS (Rolling's ``backends:...``); a reader keeps the 13 it knows and ignores the rest,
as rmw_zenoh does.

The GID of an entity, in the attachment of every sample a publisher sends, is the XXH3 128-bit hash
of its token's key expression: the low 64 bits then the high 64 bits, each little-endian.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum

from zenfdi.errors import WireError

ADMIN_SPACE = "@ros2_lv"
NODE_CHUNKS = 9  # chunks of a node's token
TOPIC_CHUNKS = 13  # chunks of a publisher's or subscription's token
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE since Iron

# rmw/types.h enums
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
AUTOMATIC = 1
INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE: (s, ns)


class Kind(Enum):
    """The entity kinds a token names (services and clients: ``SS``, ``SC``, which zenfdi never declares)."""

    NODE = "NN"
    PUBLISHER = "MP"
    SUBSCRIPTION = "MS"
    SERVICE = "SS"
    CLIENT = "SC"


@dataclass(frozen=True)
class Qos:
    """An endpoint's QoS, with rmw_zenoh's defaults (``qos.cpp``: reliable, volatile, keep last 42,
    infinite deadline, lifespan and lease, automatic liveliness)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: int = AUTOMATIC
    lease: tuple[int, int] = INFINITE


DEFAULT_QOS = Qos()
# rclcpp's and rclpy's default profile (reliable, volatile, keep last 10): what ros2 topic echo subscribes with
ROS_DEFAULT_QOS = Qos(depth=10)


def encode_qos(qos: Qos) -> str:
    """rmw_zenoh's ``qos_to_keyexpr``: each field written only where it differs from :data:`DEFAULT_QOS`,
    ``reliability:durability:history,depth:deadline_s,ns:lifespan_s,ns:liveliness,lease_s,lease_ns``;
    the default profile of rclcpp is ``::,10:,:,:,,``."""

    def part(value: int, default: int) -> str:
        return "" if value == default else str(value)

    d = DEFAULT_QOS
    return ":".join(
        (
            part(qos.reliability, d.reliability),
            part(qos.durability, d.durability),
            f"{part(qos.history, d.history)},{part(qos.depth, d.depth)}",
            f"{part(qos.deadline[0], d.deadline[0])},{part(qos.deadline[1], d.deadline[1])}",
            f"{part(qos.lifespan[0], d.lifespan[0])},{part(qos.lifespan[1], d.lifespan[1])}",
            f"{part(qos.liveliness, d.liveliness)},{part(qos.lease[0], d.lease[0])},{part(qos.lease[1], d.lease[1])}",
        )
    )


def decode_qos(text: str) -> Qos:
    """The inverse of :func:`encode_qos` (an empty field is the default). Lenient where rmw_zenoh's
    Jazzy parser is strict: a component missing at the end of a section (the liveliness section of
    the ``::,10:,:,:,`` tokens of rmw_zenoh's own graph-cache tests has two of three) is the default."""
    parts = text.split(":")
    if len(parts) != 6:
        raise WireError(f"QoS: expected 6 ':'-separated sections but found {len(parts)} in {text!r}")
    sizes = (1, 1, 2, 2, 2, 3)
    sections = []
    for index, (part, size) in enumerate(zip(parts, sizes, strict=True)):
        section = part.split(",")
        if len(section) > size:
            raise WireError(f"QoS: expected at most {size} components in section {index + 1} of {text!r}")
        sections.append(section + [""] * (size - len(section)))

    def number(value: str, default: int) -> int:
        if value == "":
            return default
        if not value.isdigit():
            raise WireError(f"QoS: expected a number but found {value!r} in {text!r}")
        return int(value)

    d = DEFAULT_QOS
    (rel,), (dur,), (hist, depth), (dl_s, dl_ns), (ls_s, ls_ns), (live, lease_s, lease_ns) = sections
    return Qos(
        reliability=number(rel, d.reliability),
        durability=number(dur, d.durability),
        history=number(hist, d.history),
        depth=number(depth, d.depth),
        deadline=(number(dl_s, d.deadline[0]), number(dl_ns, d.deadline[1])),
        lifespan=(number(ls_s, d.lifespan[0]), number(ls_ns, d.lifespan[1])),
        liveliness=number(live, d.liveliness),
        lease=(number(lease_s, d.lease[0]), number(lease_ns, d.lease[1])),
    )


def mangle(name: str) -> str:
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


@dataclass(frozen=True)
class Topic:
    """What a publisher's or subscription's token adds to its node's: the topic, the DDS type name, the
    type hash and the QoS."""

    name: str  # fully qualified, /a/b
    type: str  # DDS type name, geometry_msgs::msg::dds_::Twist_
    hash: str  # RIHS01_...
    qos: Qos = ROS_DEFAULT_QOS


@dataclass(frozen=True)
class Entity:
    """A node, publisher or subscription of the ROS 2 graph (``topic`` is None for a node)."""

    domain: int
    zid: str
    nid: int
    id: int
    kind: Kind
    namespace: str  # /, /zenfdi
    node: str
    enclave: str = "/"
    topic: Topic | None = None
    extra: tuple[str, ...] = field(default=())  # chunks after the QoS, kept as read

    def token(self) -> str:
        """The liveliness token's key expression."""
        chunks = [
            ADMIN_SPACE,
            str(self.domain),
            self.zid,
            str(self.nid),
            str(self.id),
            self.kind.value,
            mangle(self.enclave),
            mangle(self.namespace),
            mangle(self.node),
        ]
        if self.topic is not None:
            topic = self.topic
            chunks += [mangle(topic.name), mangle(topic.type), mangle(topic.hash), encode_qos(topic.qos)]
        return "/".join([*chunks, *self.extra])

    def gid(self) -> bytes:
        """The entity's 16-byte GID: XXH3-128 of the token, low half then high half, little-endian."""
        import xxhash

        return xxhash.xxh3_128_intdigest(self.token().encode()).to_bytes(GID_SIZE, "little")

    def with_topic(self, kind: Kind, entity_id: int, topic: Topic) -> Entity:
        """A publisher or subscription of this node."""
        return replace(self, kind=kind, id=entity_id, topic=topic, extra=())


def node_entity(domain: int, zid: str, nid: int, namespace: str, node: str) -> Entity:
    return Entity(domain, zid, nid, nid, Kind.NODE, namespace, node)


def parse_token(key: str) -> Entity:
    """An entity from its token's key expression (rmw_zenoh's ``Entity::make``)."""
    chunks = key.split("/")
    if len(chunks) < NODE_CHUNKS:
        raise WireError(f"liveliness token: expected at least {NODE_CHUNKS} chunks but found {len(chunks)} in {key!r}")
    if chunks[0] != ADMIN_SPACE:
        raise WireError(f"liveliness token: expected admin space {ADMIN_SPACE} but found {chunks[0]!r}")
    if any(not c for c in chunks):
        raise WireError(f"liveliness token: expected no empty chunk but found one in {key!r}")
    try:
        kind = Kind(chunks[5])
    except ValueError:
        raise WireError(
            f"liveliness token: expected an entity kind NN, MP, MS, SS or SC, found {chunks[5]!r}"
        ) from None
    numbers = (chunks[1], chunks[3], chunks[4])
    if not all(n.isdigit() for n in numbers):
        raise WireError(f"liveliness token: expected numbers for domain, node and entity ids but found {numbers}")
    topic, extra = None, tuple(chunks[NODE_CHUNKS:])
    if kind is not Kind.NODE:
        if len(chunks) < TOPIC_CHUNKS:
            raise WireError(
                f"liveliness token: expected {TOPIC_CHUNKS} chunks for {kind.value} but found {len(chunks)} in {key!r}"
            )
        name, type_name, type_hash, qos = chunks[NODE_CHUNKS:TOPIC_CHUNKS]
        topic = Topic(demangle(name), demangle(type_name), demangle(type_hash), decode_qos(qos))
        extra = tuple(chunks[TOPIC_CHUNKS:])
    return Entity(
        domain=int(chunks[1]),
        zid=chunks[2],
        nid=int(chunks[3]),
        id=int(chunks[4]),
        kind=kind,
        enclave=demangle(chunks[6]),
        namespace=demangle(chunks[7]),
        node=demangle(chunks[8]),
        topic=topic,
        extra=extra,
    )


def graph_expr(domain: int) -> str:
    """Every token of a domain (what a ROS 2 context watches)."""
    return f"{ADMIN_SPACE}/{domain}/**"
