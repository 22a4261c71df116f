"""A fake ROS 2 node written with zenoh-python and rosbags only, following rmw_zenoh's conventions on
its own (not through zenfdi.ros2): a team of unicycles that publishes each robot's PoseStamped and
integrates the Twist it receives, and a listener of everything the adapter publishes.

It writes what an rmw_zenoh Jazzy node writes: data keys ``<domain>/<topic>/<DDS type>/<RIHS01 hash>``,
CDR payloads, the 33-byte attachment (int64 sequence number from 1, int64 source timestamp in ns,
16-byte GID = XXH3-128 of the entity's liveliness token, low then high half, little-endian) and
liveliness tokens for its node, publishers and subscriptions.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
POSE_STAMPED, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Twist"
QOS = "::,10:,:,:,,"  # rclcpp's default profile as rmw_zenoh writes it


def dds(type_name: str) -> str:
    package, kind, name = type_name.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def key_of(domain: int, topic: str, type_name: str) -> str:
    return f"{domain}/{topic.strip('/')}/{dds(type_name)}/{STORE.hash_rihs01(type_name)}"


def token_of(
    domain: int, zid: str, nid: int, eid: int, kind: str, ns: str, node: str, topic: str = "", type_name: str = ""
):
    head = f"@ros2_lv/{domain}/{zid}/{nid}/{eid}/{kind}/%/{ns.replace('/', '%')}/{node}"
    if not topic:
        return head
    return f"{head}/{topic.replace('/', '%')}/{dds(type_name)}/{STORE.hash_rihs01(type_name)}/{QOS}"


def gid_of(token: str) -> bytes:
    value = xxhash.xxh3_128_intdigest(token.encode())
    return struct.pack("<QQ", value & (2**64 - 1), value >> 64)


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    return struct.pack("<qq", seq, stamp_ns) + bytes([16]) + gid


def read_attachment(data: bytes) -> tuple[int, int, bytes]:
    assert len(data) == 33 and data[16] == 16, data.hex()
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, data[17:]


@dataclass
class Heard:
    """What the listener got on one key: (sequence, stamp ns, gid) of each sample, and the payloads."""

    attachments: list[tuple[int, int, bytes]] = field(default_factory=list)
    payloads: list[bytes] = field(default_factory=list)


class FakeTeam:
    """``count`` unicycles starting at ``points`` (near-identity points ``offset`` ahead of the axle,
    heading ``heading``), each publishing ``/robot<i>/pose`` at ``rate`` Hz and obeying ``/robot<i>/cmd_vel``.

    ``router=True``: its session is the ROS 2 side's router (as ``rmw_zenohd``), listening on
    ``endpoint``, rather than a client connecting to it."""

    def __init__(
        self,
        endpoint: str,
        points: np.ndarray,
        heading: float,
        offset: float,
        rate: float = 50.0,
        domain: int = 0,
        listen: tuple[str, ...] = (),
        router: bool = False,
    ) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("router" if router else "client"))
        conf.insert_json5("listen/endpoints" if router else "connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.zid = str(self.session.zid())
        self.domain, self.rate, self.count = domain, rate, len(points)
        self.heading = np.full(self.count, heading)
        self.centre = np.asarray(points, float) - offset * np.column_stack([np.cos(self.heading), np.sin(self.heading)])
        self.twist = np.zeros((self.count, 2))  # held (v, w)
        self.lock = threading.Lock()
        self.commands_seen: dict[int, list[tuple[int, int, bytes]]] = defaultdict(list)
        self.heard: dict[str, Heard] = defaultdict(Heard)
        self.tokens: dict[str, bool] = {}
        self._keep: list[object] = []
        node = token_of(domain, self.zid, 0, 0, "NN", "/", "fake_team")
        self._keep.append(self.session.liveliness().declare_token(node))
        self.publishers = []
        eid = 1
        for i in range(1, self.count + 1):
            topic = f"/robot{i}/pose"
            token = token_of(domain, self.zid, 0, eid, "MP", "/", "fake_team", topic, POSE_STAMPED)
            self._keep.append(self.session.liveliness().declare_token(token))
            publisher = self.session.declare_publisher(key_of(domain, topic, POSE_STAMPED))
            self.publishers.append((publisher, gid_of(token)))
            cmd = f"/robot{i}/cmd_vel"
            token = token_of(domain, self.zid, 0, eid + 1, "MS", "/", "fake_team", cmd, TWIST)
            self._keep.append(self.session.liveliness().declare_token(token))
            callback = zenoh.handlers.Callback(lambda s, row=i - 1: self._on_twist(row, s), indirect=False)
            self._keep.append(self.session.declare_subscriber(key_of(domain, cmd, TWIST), callback))
            eid += 2
        for expr in listen:
            self._keep.append(
                self.session.declare_subscriber(expr, zenoh.handlers.Callback(self._on_heard, indirect=False))
            )
        self._keep.append(
            self.session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", self._on_token, history=True)
        )
        self.sequence = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name="fake-team")
        self.thread.start()

    def _on_twist(self, row: int, sample: zenoh.Sample) -> None:
        message = STORE.deserialize_cdr(sample.payload.to_bytes(), TWIST)
        assert sample.attachment is not None, "a Twist without the rmw_zenoh attachment"
        with self.lock:
            self.twist[row] = (message.linear.x, message.angular.z)
            self.commands_seen[row + 1].append(read_attachment(sample.attachment.to_bytes()))

    def _on_heard(self, sample: zenoh.Sample) -> None:
        heard = self.heard[str(sample.key_expr)]
        if sample.attachment is not None:
            heard.attachments.append(read_attachment(sample.attachment.to_bytes()))
        heard.payloads.append(sample.payload.to_bytes())

    def _on_token(self, sample: zenoh.Sample) -> None:
        self.tokens[str(sample.key_expr)] = sample.kind == zenoh.SampleKind.PUT

    def _integrate(self, dt: float) -> None:
        """Exact unicycle motion under the held (v, w) for dt s."""
        with self.lock:
            v, w = self.twist[:, 0].copy(), self.twist[:, 1].copy()
        th = self.heading
        turning = np.abs(w) > 1e-12
        safe = np.where(turning, w, 1.0)
        dx = np.where(turning, v / safe * (np.sin(th + w * dt) - np.sin(th)), v * dt * np.cos(th))
        dy = np.where(turning, -v / safe * (np.cos(th + w * dt) - np.cos(th)), v * dt * np.sin(th))
        self.centre = self.centre + np.column_stack([dx, dy])
        self.heading = th + w * dt

    def _publish(self, now_ns: int) -> None:
        self.sequence += 1
        sec, nanosec = divmod(now_ns, 1_000_000_000)
        for row, (publisher, gid) in enumerate(self.publishers):
            half = 0.5 * self.heading[row]
            message = T[POSE_STAMPED](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="map"
                ),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=self.centre[row, 0], y=self.centre[row, 1], z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
                ),
            )
            payload = bytes(STORE.serialize_cdr(message, POSE_STAMPED))
            publisher.put(payload, attachment=attachment(self.sequence, now_ns, gid))

    def _run(self) -> None:
        period = 1.0 / self.rate
        last = time.monotonic()
        deadline = last
        while not self.stop.is_set():
            now = time.monotonic()
            self._integrate(now - last)
            last = now
            self._publish(time.time_ns())
            deadline += period
            self.stop.wait(max(0.0, deadline - time.monotonic()))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        for entity in self._keep:
            undeclare = getattr(entity, "undeclare", None)
            if undeclare is not None:
                undeclare()
        self.session.close()


POSE_ARRAY, DIAG = "geometry_msgs/msg/PoseArray", "diagnostic_msgs/msg/DiagnosticArray"
