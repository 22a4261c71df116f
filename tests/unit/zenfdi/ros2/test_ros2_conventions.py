"""rmw_zenoh's conventions against golden values: type hashes, data keys, liveliness tokens (those of
rmw_zenoh's own graph-cache tests, and of a real Jazzy talker), QoS strings, attachment bytes, and CDR
bytes from rosbags, round-tripped."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xxhash
from zenoh import ext

from zenfdi.errors import ScenarioError, WireError
from zenfdi.ros2 import attachment
from zenfdi.ros2.graph import (
    BEST_EFFORT,
    DEFAULT_QOS,
    KEEP_ALL,
    ROS_DEFAULT_QOS,
    TRANSIENT_LOCAL,
    Entity,
    Kind,
    Qos,
    Topic,
    decode_qos,
    encode_qos,
    node_entity,
    parse_token,
)
from zenfdi.ros2.messages import (
    DIAGNOSTIC_ARRAY,
    ERROR,
    ODOMETRY,
    OK,
    POSE_ARRAY,
    POSE_STAMPED,
    TWIST,
    StampedPose,
    Status,
    _fast_pose,
    _fast_pose_stamped,
    _planar,
    decode_diagnostics,
    decode_pose,
    decode_pose_array,
    decode_twist,
    encode_diagnostics,
    encode_odometry,
    encode_pose_array,
    encode_pose_stamped,
    encode_twist,
    store,
)
from zenfdi.ros2.topics import check_topic, data_key, dds_type_name, out_topics, type_hash

# RIHS01 hashes of ROS 2 Jazzy as they appear in keys of real rmw_zenoh nodes: std_msgs/String is the one of
# rmw_zenoh's design examples; the others from other projects' captures (PoseStamped only as a prefix). No
# capture of PoseArray or DiagnosticArray was found: TFMessage, JointState and LaserScan have what those add
# to the others (unbounded sequences of nested types, of strings, of numbers), so rosbags' hashing of them
# is checked too.
GOLDEN_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    ODOMETRY: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
}
POSE_STAMPED_PREFIX = "RIHS01_10f3786d7d40fd2b"

# rmw_zenoh_cpp/test/test_graph_cache.cpp (Rolling, 2026): tokens with a trailing chunk after the QoS
GRAPH_CACHE_TOKENS = [
    "@ros2_lv/0/session99/0/1/MP/%/%/my_test_node/%test_pub_removal_topic/"
    "std_msgs::msg::dds_::String_/RIHS01_abc123/::,10:,:,:,/backends:cpu:;cuda:meta",
    "@ros2_lv/0/session99/0/1/MP/%/%/cascade_node/%test_node_cascade_topic/"
    "std_msgs::msg::dds_::String_/RIHS01_abc123/::,10:,:,:,/backends:cpu:",
    "@ros2_lv/0/session99/0/0/NN/%/%/cascade_node",
]
# a Jazzy demo talker (depth 7) as other projects captured it
TALKER_NODE = "@ros2_lv/0/6eeb7dddf6026d46786c8f11706568af/0/0/NN/%/%/talker"
TALKER_PUBLISHER = (
    "@ros2_lv/0/6eeb7dddf6026d46786c8f11706568af/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
)


@pytest.mark.parametrize("type_name", sorted(GOLDEN_HASHES))
def test_rosbags_type_hashes_are_the_ones_ros_2_jazzy_puts_in_keys(type_name):
    assert type_hash(type_name) == GOLDEN_HASHES[type_name]


def test_every_type_the_adapter_uses_has_a_rihs01_hash():
    assert type_hash(POSE_STAMPED).startswith(POSE_STAMPED_PREFIX)
    for type_name in (POSE_ARRAY, DIAGNOSTIC_ARRAY, TWIST, ODOMETRY, POSE_STAMPED):
        digest = type_hash(type_name)
        assert digest.startswith("RIHS01_") and len(digest) == 7 + 64 and int(digest[7:], 16) >= 0


def test_data_keys_are_domain_topic_dds_type_and_hash():
    assert (
        data_key(0, "/chatter", "std_msgs/msg/String")
        == f"0/chatter/std_msgs::msg::dds_::String_/{GOLDEN_HASHES['std_msgs/msg/String']}"
    )
    assert data_key(3, "/mobile_base/commands/velocity", TWIST) == (
        f"3/mobile_base/commands/velocity/geometry_msgs::msg::dds_::Twist_/{GOLDEN_HASHES[TWIST]}"
    )
    assert dds_type_name(DIAGNOSTIC_ARRAY) == "diagnostic_msgs::msg::dds_::DiagnosticArray_"
    assert out_topics("/zenfdi", 3) == {
        "estimate": "/zenfdi/robot_3/estimate",
        "diagnostics": "/zenfdi/robot_3/diagnostics",
        "alarms": "/zenfdi/robot_3/alarms",
    }
    assert out_topics("/", 1)["estimate"] == "/robot_1/estimate"


@pytest.mark.parametrize("bad", ["robot1/pose", "/robot1/", "//a", "/1robot", "/a b", "/a/-b", ""])
def test_a_topic_that_is_not_a_fully_qualified_ros_name_is_refused_in_one_line(bad):
    with pytest.raises(ScenarioError, match="expected a fully qualified ROS 2 name") as info:
        check_topic(bad)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("token", GRAPH_CACHE_TOKENS)
def test_the_tokens_of_rmw_zenohs_graph_cache_tests_parse_and_round_trip(token):
    entity = parse_token(token)
    assert entity.token() == token.replace("/::,10:,:,:,/", "/::,10:,:,:,,/")  # written back with all 3 components
    assert parse_token(entity.token()) == entity
    assert entity.zid == "session99" and entity.namespace == "/" and entity.enclave == "/"
    if entity.kind is Kind.NODE:
        assert (entity.nid, entity.id, entity.node, entity.topic) == (0, 0, "cascade_node", None)
        return
    assert entity.kind is Kind.PUBLISHER and (entity.nid, entity.id) == (0, 1)
    assert entity.topic is not None and entity.topic.name.startswith("/test_")
    assert entity.topic.type == "std_msgs::msg::dds_::String_" and entity.topic.hash == "RIHS01_abc123"
    assert entity.topic.qos == Qos(depth=10)  # a liveliness section of two components: the rest default
    assert entity.extra[0].startswith("backends:cpu:")


def test_a_token_built_like_a_jazzy_talker_is_byte_for_byte_the_talkers():
    node = node_entity(0, "6eeb7dddf6026d46786c8f11706568af", 0, "/", "talker")
    assert node.token() == TALKER_NODE
    topic = Topic("/chatter", dds_type_name("std_msgs/msg/String"), type_hash("std_msgs/msg/String"), Qos(depth=7))
    assert node.with_topic(Kind.PUBLISHER, 11, topic).token() == TALKER_PUBLISHER
    assert parse_token(TALKER_PUBLISHER).topic == topic


def test_namespaces_and_names_are_mangled_slash_to_percent():
    node = node_entity(7, "abc", 2, "/zenfdi/team", "adapter")
    topic = Topic("/zenfdi/robot_1/estimate", "geometry_msgs::msg::dds_::PoseArray_", "RIHS01_x")
    entity = node.with_topic(Kind.SUBSCRIPTION, 5, topic)
    assert entity.token() == "@ros2_lv/7/abc/2/5/MS/%/%zenfdi%team/adapter/%zenfdi%robot_1%estimate/" + (
        "geometry_msgs::msg::dds_::PoseArray_/RIHS01_x/::,10:,:,:,,"
    )
    assert parse_token(entity.token()) == entity


@pytest.mark.parametrize(
    ("bad", "expected"),
    [
        ("@ros2_lv/0/z/0/0/NN/%/%", "at least 9 chunks"),
        ("@other/0/z/0/0/NN/%/%/n", "admin space"),
        ("@ros2_lv/0/z/0/0/XX/%/%/n", "entity kind"),
        ("@ros2_lv/0/z/0/1/MP/%/%/n/%t", "13 chunks"),
        ("@ros2_lv/x/z/0/0/NN/%/%/n", "numbers"),
        ("@ros2_lv/0/z/0/1/MP/%/%/n/%t/T_/H/1:2", "6 ':'-separated"),
    ],
)
def test_a_malformed_token_raises_a_wire_error(bad, expected):
    with pytest.raises(WireError, match=expected):
        parse_token(bad)


def test_qos_is_written_relative_to_rmw_zenohs_defaults():
    assert encode_qos(DEFAULT_QOS) == "::,:,:,:,,"
    assert encode_qos(ROS_DEFAULT_QOS) == "::,10:,:,:,,"
    sensor = Qos(reliability=BEST_EFFORT, durability=TRANSIENT_LOCAL, history=KEEP_ALL, depth=5, deadline=(1, 500))
    assert encode_qos(sensor) == "2:1:2,5:1,500:,:,,"
    for qos in (DEFAULT_QOS, ROS_DEFAULT_QOS, sensor, Qos(lease=(3, 0), liveliness=3)):
        assert decode_qos(encode_qos(qos)) == qos


def test_the_gid_is_xxh3_128_of_the_token_low_half_first_little_endian():
    assert xxhash.xxh3_128(b"").hexdigest() == "99aa06d3014798d86001c324468d497f"  # the algorithm's known answer
    entity = parse_token(TALKER_PUBLISHER)
    value = int(xxhash.xxh3_128(TALKER_PUBLISHER.encode()).hexdigest(), 16)
    low, high = value & (2**64 - 1), value >> 64
    assert entity.gid() == low.to_bytes(8, "little") + high.to_bytes(8, "little")


def test_the_attachment_is_what_zenohs_own_serializer_writes_for_int64_int64_and_16_bytes():
    gid = bytes(range(16))
    ours = attachment.encode(42, 1_700_000_000_123_456_789, gid)
    theirs = ext.z_serialize((ext.Int64(42), ext.Int64(1_700_000_000_123_456_789), gid)).to_bytes()
    assert ours == theirs and len(ours) == attachment.SIZE == 33
    assert attachment.decode(ours) == attachment.Attachment(42, 1_700_000_000_123_456_789, gid)


def test_the_labelled_attachment_of_jazzy_up_to_0_2_3_is_read_too():
    gid = bytes(range(16, 32))
    old = ext.z_serialize(("sequence_number", ext.Int64(7), "source_timestamp", ext.Int64(9), "source_gid", gid))
    assert attachment.decode(old.to_bytes()) == attachment.Attachment(7, 9, gid)


@pytest.mark.parametrize("bad", [b"", b"\x00" * 32, b"\x00" * 16 + b"\x0f" + b"\x00" * 16, b"\x0fsequence_number"])
def test_a_malformed_attachment_raises_a_wire_error(bad):
    with pytest.raises(WireError):
        attachment.decode(bad)


# CDR payloads as rosbags 0.11.9 writes them (Jazzy store): the encapsulation header 00 01 00 00 (CDR,
# little-endian) then the fields, aligned as CDR wants
GOLDEN_TWIST = bytes.fromhex(
    "00010000" + "000000000000f03f" + "0000000000000000" * 4 + "000000000000e03f"
)  # linear (1, 0, 0), angular (0, 0, 0.5)
GOLDEN_POSE_STAMPED = bytes.fromhex(
    "00010000"  # header
    "01000000"
    "02000000"  # stamp: sec 1, nanosec 2
    "04000000"
    "6d617000"  # frame_id "map" with its NUL
    "000000000000f03f"
    "0000000000000040"
    "0000000000000000"  # position (1, 2, 0)
    "0000000000000000"
    "0000000000000000"
    "0000000000000000"
    "000000000000f03f"  # orientation (0, 0, 0, 1)
)


def test_cdr_bytes_are_rosbags_golden_ones_and_round_trip():
    assert encode_twist(1.0, 0.0, 0.5) == GOLDEN_TWIST
    rosbags = store()
    vector = rosbags.types["geometry_msgs/msg/Vector3"]
    for vx, vy, wz in ((0.1, -0.2, 3.0), (0.0, 0.0, 0.0), (-1e-9, 7.5, -2.25)):
        twist = rosbags.types[TWIST](linear=vector(x=vx, y=vy, z=0.0), angular=vector(x=0.0, y=0.0, z=wz))
        assert encode_twist(vx, vy, wz) == bytes(rosbags.serialize_cdr(twist, TWIST))
    assert decode_twist(GOLDEN_TWIST) == (1.0, 0.0, 0.5)
    pose = StampedPose(1_000_000_002, "map", 1.0, 2.0, 0.0)
    assert encode_pose_stamped(pose) == GOLDEN_POSE_STAMPED
    assert decode_pose(GOLDEN_POSE_STAMPED, POSE_STAMPED) == pose


def test_poses_odometry_estimates_and_diagnostics_round_trip():
    pose = StampedPose(1_700_000_000_250_000_000, "odom", -1.5, 0.25, 2.5)
    back = decode_pose(encode_pose_stamped(pose), POSE_STAMPED)
    assert back.stamp_ns == pose.stamp_ns and math.isclose(back.yaw, 2.5) and (back.x, back.y) == (-1.5, 0.25)
    odom = decode_pose(encode_odometry(pose), ODOMETRY)
    assert odom.stamp_ns == pose.stamp_ns and math.isclose(odom.yaw, 2.5) and odom.frame == "odom"
    points = np.array([[0.0, 1.0], [2.5, -3.0], [1e-3, 7.0]])
    stamp, frame, decoded = decode_pose_array(encode_pose_array(5, "map", points))
    assert (stamp, frame) == (5, "map") and np.array_equal(decoded, points)
    statuses = [Status(ERROR, "observer 1 on robot 2", "fault alarm raised", "robot_2", (("residual", "0.3"),))]
    assert decode_diagnostics(encode_diagnostics(9, statuses)) == (9, statuses)


@pytest.mark.parametrize("junk", [b"", b"\x00\x01\x00\x00", b"\xff" * 7, GOLDEN_TWIST[:20]])
def test_a_payload_that_is_not_cdr_raises_a_wire_error(junk):
    with pytest.raises(WireError):
        decode_pose(junk, POSE_STAMPED)


def test_a_pose_with_a_non_finite_number_is_refused():
    nan = GOLDEN_POSE_STAMPED[:20] + bytes.fromhex("000000000000f87f") + GOLDEN_POSE_STAMPED[28:]
    with pytest.raises(WireError, match="finite"):
        decode_pose(nan, POSE_STAMPED)


def test_an_entity_is_hashable_data():
    entity = Entity(0, "z", 0, 0, Kind.NODE, "/", "n")
    assert {entity: 1}[parse_token(entity.token())] == 1


FRAMES = ["", "m", "map", "odom", "base_link", "world_frame_7", "é", "x" * 13]


def rosbags_pose(frame: str, yaw: float, position=(0.5, -2.0, 9.0), stamp=(17, 999)):
    t = store().types
    return t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=position[0], y=position[1], z=position[2]),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )


def rosbags_header(frame: str, stamp=(17, 999)):
    t = store().types
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]), frame_id=frame
    )


def rosbags_odometry(frame: str, child: str, yaw: float, stamp=(17, 999)):
    t = store().types
    covariance = np.arange(36, dtype=float)
    vector = t["geometry_msgs/msg/Vector3"]
    twist = t[TWIST](linear=vector(x=0.1, y=0.2, z=0.3), angular=vector(x=0.4, y=0.5, z=0.6))
    return t[ODOMETRY](
        header=rosbags_header(frame, stamp),
        child_frame_id=child,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=rosbags_pose(frame, yaw), covariance=covariance),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=covariance + 1.0),
    )


@pytest.mark.parametrize("frame", FRAMES)
def test_the_direct_pose_stamped_reader_is_field_for_field_rosbags_for_every_frame_length(frame):
    rosbags = store()
    for yaw, stamp in ((0.0, (17, 999)), (1.0, (0, 0)), (-3.0, (-5, 999_999_999)), (2.0, (2**31 - 1, 1))):
        message = rosbags.types[POSE_STAMPED](header=rosbags_header(frame, stamp), pose=rosbags_pose(frame, yaw))
        payload = bytes(rosbags.serialize_cdr(message, POSE_STAMPED))
        reference = rosbags.deserialize_cdr(payload, POSE_STAMPED)
        pose = _fast_pose_stamped(payload)
        assert pose is not None and pose == _planar(reference.header, reference.pose)  # exact, every field
        assert (pose.stamp_ns, pose.frame, pose.x, pose.y) == (stamp[0] * 1_000_000_000 + stamp[1], frame, 0.5, -2.0)
        assert math.isclose(pose.yaw, yaw, abs_tol=1e-12)
        big_endian = bytes(rosbags.serialize_cdr(message, POSE_STAMPED, little_endian=False))
        assert _fast_pose_stamped(big_endian) is None and decode_pose(big_endian, POSE_STAMPED) == pose


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("child", ["", "b", "base_link", "ü" * 3])
def test_the_direct_odometry_reader_is_field_for_field_rosbags_for_every_frame_length(frame, child):
    rosbags = store()
    for yaw in (0.0, 1.0, -3.0):
        payload = bytes(rosbags.serialize_cdr(rosbags_odometry(frame, child, yaw), ODOMETRY))
        reference = rosbags.deserialize_cdr(payload, ODOMETRY)
        pose = _fast_pose(payload, odometry=True)
        assert pose is not None and pose == _planar(reference.header, reference.pose.pose)
        assert decode_pose(payload, ODOMETRY) == pose and pose.frame == frame
        assert _fast_pose(payload, odometry=False) is None  # an Odometry is no PoseStamped
        big_endian = bytes(rosbags.serialize_cdr(rosbags_odometry(frame, child, yaw), ODOMETRY, little_endian=False))
        assert _fast_pose(big_endian, odometry=True) is None and decode_pose(big_endian, ODOMETRY) == pose


def rosbags_planar(payload: bytes, kind: str):
    """What the adapter made of a pose through rosbags alone: the planar pose, or None if refused."""
    try:
        message = store().deserialize_cdr(payload, kind)
        return _planar(message.header, message.pose if kind == POSE_STAMPED else message.pose.pose)
    except Exception:  # noqa: BLE001 - rosbags refuses junk with many types, _planar with a WireError
        return None


def test_the_direct_readers_refuse_what_they_do_not_read_and_rosbags_decides():
    rosbags = store()
    message = rosbags.types[POSE_STAMPED](header=rosbags_header("map"), pose=rosbags_pose("map", 0.5))
    good = bytes(rosbags.serialize_cdr(message, POSE_STAMPED))
    odometry = bytes(rosbags.serialize_cdr(rosbags_odometry("odom", "base", 0.5), ODOMETRY))
    nan = bytes.fromhex("000000000000f87f")
    cases = [
        (good + bytes(8), POSE_STAMPED, "refused"),  # trailing bytes
        (good[:-1], POSE_STAMPED, "refused"),  # cut short
        (good[:12] + bytes.fromhex("ff000000") + good[16:], POSE_STAMPED, "refused"),  # frame past the end
        (good[:19] + b"x" + good[20:], POSE_STAMPED, "refused"),  # the frame without its NUL
        (good[:16] + b"\xff" + good[17:], POSE_STAMPED, "refused"),  # not UTF-8
        (good[:20] + nan + good[28:], POSE_STAMPED, "refused"),  # x not finite
        (good[:36] + nan + good[44:], POSE_STAMPED, "read"),  # z not finite: not used, as through rosbags
        (odometry[:-8], ODOMETRY, "refused"),
        (odometry[:24] + bytes.fromhex("ffff0000") + odometry[28:], ODOMETRY, "refused"),  # child frame too long
        (odometry[:21] + b"\xff" + odometry[22:], ODOMETRY, "read"),  # a padding byte: ignored, as by rosbags
    ]
    for payload, kind, outcome in cases:
        expected = rosbags_planar(payload, kind)
        assert (expected is not None) == (outcome == "read")
        fast = _fast_pose(payload, kind == ODOMETRY)
        assert fast is None or fast == expected
        if expected is None:
            with pytest.raises(WireError):
                decode_pose(payload, kind)
        else:
            assert decode_pose(payload, kind) == expected


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("count", [0, 1, 2, 5, 25])
def test_the_direct_pose_array_writer_writes_rosbags_bytes(frame, count):
    rosbags = store()
    t = rosbags.types
    points = np.random.default_rng(count).normal(size=(count, 2))
    for stamp in (0, 1_700_000_000_250_000_001, (2**31 - 1) * 1_000_000_000 + 999_999_999):
        sec, nanosec = divmod(stamp, 1_000_000_000)
        poses = [
            t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            for x, y in points
        ]
        message = t[POSE_ARRAY](header=rosbags_header(frame, (sec, nanosec)), poses=poses)
        assert encode_pose_array(stamp, frame, points) == bytes(rosbags.serialize_cdr(message, POSE_ARRAY))


STATUS_SETS = [
    [],
    [Status(ERROR, "zenfdi: observer 1 on robot 2", "fault alarm raised", "robot_2", (("residual", "0.3"),))],
    [Status(OK, "", "", "", ())],
    [
        Status(level, name, text, hw, values)
        for level, name, text, hw, values in (
            (0, "a", "ok", "robot_1", (("residual", "0.0123"), ("threshold", "0.3"), ("t", "12.5"))),
            (1, "bb", "residual above threshold", "robot_10", (("k", ""), ("", "v"))),
            (2, "ccc", "é", "r", ()),
            (3, "dddd", "stale", "robot_25", (("x" * 7, "y" * 9),)),
        )
    ],
]


@pytest.mark.parametrize("statuses", STATUS_SETS)
def test_the_direct_diagnostic_array_writer_writes_rosbags_bytes(statuses):
    rosbags = store()
    t = rosbags.types
    pair, status = t["diagnostic_msgs/msg/KeyValue"], t["diagnostic_msgs/msg/DiagnosticStatus"]
    for stamp in (0, 1_700_000_000_250_000_001):
        sec, nanosec = divmod(stamp, 1_000_000_000)
        message = t[DIAGNOSTIC_ARRAY](
            header=rosbags_header("", (sec, nanosec)),
            status=[
                status(
                    level=s.level,
                    name=s.name,
                    message=s.message,
                    hardware_id=s.hardware_id,
                    values=[pair(key=k, value=v) for k, v in s.values],
                )
                for s in statuses
            ],
        )
        assert encode_diagnostics(stamp, statuses) == bytes(rosbags.serialize_cdr(message, DIAGNOSTIC_ARRAY))
        assert decode_diagnostics(encode_diagnostics(stamp, statuses)) == (stamp, statuses)
