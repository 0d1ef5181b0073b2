"""What ROS 2 tools on rmw_cyclonedds see of the serving suite, checked with
Eclipse Cyclone DDS (the DDS under rmw_cyclonedds) as the peer. The suite
(fetch_sim serving reach, aimer_node, pqm_node) runs with
RMW_IMPLEMENTATION=rmw_cyclonedds_cpp. Checked:

- the idle robot publishes state (episode 0), /joint_states, /tf and /clock
  before any goal; /tf_static holds base_link and table in world;
- /robot_description (a late joiner gets it) parses as URDF with yourdfpy,
  its joints are /joint_states' names, each of its joints is on /tf
  (moving) or /tf_static (fixed), and its forward kinematics from
  /joint_states gives /tf's link frames of the same stamp (robot_tf.py);
- one type per topic; every endpoint's USER_DATA is `typehash=RIHS01_<hex>;`
  (and /clock's is Jazzy's rosgraph_msgs/Clock hash); every endpoint of the
  suite is listed in some node's ros_discovery_info entry;
- parameter services in Cyclone's request layout (a {uint64 guid, int64 seq}
  header before the payload): list, get, set, describe;
- across two goals: /clock never goes back, each target's stamp equals the
  stamp of the state it answers, the second goal starts from where the arm
  was (no reset), and /pqm/markers and /tf decode with the standard types
  typed below from their upstream .msg files;
- ~/reset (std_srvs/Trigger) answers with a new scene.

Prints one JSON line of what was seen and the failed checks; exits 0 when
none failed.

Usage: ros2_conformance.py DOMAIN_ID [--timeout S]
"""

import json
import os
import re
import sys
import time
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(__file__))
# The suite's messages and those cyclone_peer already types (it also sets
# CYCLONEDDS_URI for loopback, before cyclonedds is imported).
from cyclone_peer import Clock, DiagnosticArray, Goal, Header, Log, State, Target, Time  # noqa: E402
from cyclonedds.builtin import (  # noqa: E402
    BuiltinDataReader,
    BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription,
)
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import (  # noqa: E402
    array,
    bounded_str,
    float32,
    float64,
    int32,
    int64,
    sequence,
    uint8,
    uint32,
    uint64,
)
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
import robot_tf  # noqa: E402

JAZZY_CLOCK_HASH = "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564"

# --- standard messages, as their upstream .msg files declare them ---------



@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32



@dataclass
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32
    g: float32
    b: float32
    a: float32


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32
    v: float32


@dataclass
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str
    data: sequence[uint8]


@dataclass
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header
    ns: str
    id: int32
    type: int32
    action: int32
    pose: Pose
    scale: Vector3
    color: ColorRGBA
    lifetime: Duration
    frame_locked: bool
    points: sequence[Point]
    colors: sequence[ColorRGBA]
    texture_resource: str
    texture: CompressedImage
    uv_coordinates: sequence[UVCoordinate]
    text: str
    mesh_resource: str
    mesh_file: MeshFile
    mesh_use_embedded_materials: bool


@dataclass
class MarkerArray(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[Marker]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]







@dataclass
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: array[uint8, 16]


@dataclass
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: bounded_str[256]
    node_name: bounded_str[256]
    reader_gid_seq: sequence[Gid]
    writer_gid_seq: sequence[Gid]


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid
    node_entities_info_seq: sequence[NodeEntitiesInfo]






# --- parameter services and std_srvs/Trigger in rmw_cyclonedds' layout ----


@dataclass
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: uint8
    bool_value: bool
    integer_value: int64
    double_value: float64
    string_value: str
    byte_array_value: sequence[uint8]
    bool_array_value: sequence[bool]
    integer_array_value: sequence[int64]
    double_array_value: sequence[float64]
    string_array_value: sequence[str]


def value(type_, **kw):
    v = ParameterValue(type_, False, 0, 0.0, "", [], [], [], [], [])
    for k, x in kw.items():
        setattr(v, k, x)
    return v


@dataclass
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str
    value: ParameterValue


@dataclass
class ListParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::ListParametersResult_"):
    names: sequence[str]
    prefixes: sequence[str]


@dataclass
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool
    reason: str


@dataclass
class FloatingPointRange(IdlStruct, typename="rcl_interfaces::msg::dds_::FloatingPointRange_"):
    from_value: float64
    to_value: float64
    step: float64


@dataclass
class IntegerRange(IdlStruct, typename="rcl_interfaces::msg::dds_::IntegerRange_"):
    from_value: int64
    to_value: int64
    step: uint64


@dataclass
class ParameterDescriptor(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterDescriptor_"):
    name: str
    type: uint8
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    floating_point_range: sequence[FloatingPointRange, 1]
    integer_range: sequence[IntegerRange, 1]


# rmw_cyclonedds: every request and reply starts with cdds_request_header_t.
@dataclass
class ListRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::ListParameters_Request_"):
    guid: uint64
    seq: int64
    prefixes: sequence[str]
    depth: uint64


@dataclass
class ListReply(IdlStruct, typename="rcl_interfaces::srv::dds_::ListParameters_Response_"):
    guid: uint64
    seq: int64
    result: ListParametersResult


@dataclass
class GetRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Request_"):
    guid: uint64
    seq: int64
    names: sequence[str]


@dataclass
class GetReply(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Response_"):
    guid: uint64
    seq: int64
    values: sequence[ParameterValue]


@dataclass
class SetRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Request_"):
    guid: uint64
    seq: int64
    parameters: sequence[Parameter]


@dataclass
class SetReply(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Response_"):
    guid: uint64
    seq: int64
    results: sequence[SetParametersResult]


@dataclass
class DescribeRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::DescribeParameters_Request_"):
    guid: uint64
    seq: int64
    names: sequence[str]


@dataclass
class DescribeReply(IdlStruct, typename="rcl_interfaces::srv::dds_::DescribeParameters_Response_"):
    guid: uint64
    seq: int64
    descriptors: sequence[ParameterDescriptor]


@dataclass
class TriggerRequest(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
class TriggerReply(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    guid: uint64
    seq: int64
    success: bool
    message: str


RELIABLE = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(64))
LATCHED = Qos(
    Policy.Reliability.Reliable(1_000_000_000),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(100),
)
CLIENT_GUID = 0x5051_4D00_C0FF_EE01
TYPEHASH = re.compile(rb"^typehash=RIHS01_[0-9a-f]{64};$")


class Peer:
    def __init__(self, domain):
        self.dp = DomainParticipant(domain)
        self.readers = {}
        self.seq = 0

    def reader(self, topic, type_, qos=RELIABLE):
        if topic not in self.readers:
            self.readers[topic] = DataReader(self.dp, Topic(self.dp, topic, type_), qos=qos)
        return self.readers[topic]

    def call(self, service, req_type, reply_type, timeout=5.0, **fields):
        """One request in rmw_cyclonedds' layout; the reply for it, or None."""
        writer = DataWriter(self.dp, Topic(self.dp, f"rq/{service}Request", req_type), qos=RELIABLE)
        reader = self.reader(f"rr/{service}Reply", reply_type)
        time.sleep(1.0)  # discovery of the new endpoints
        self.seq += 1
        writer.write(req_type(guid=CLIENT_GUID, seq=self.seq, **fields))
        deadline = time.time() + timeout
        while time.time() < deadline:
            for r in reader.take(N=16):
                if r.guid == CLIENT_GUID and r.seq == self.seq:
                    return r
            time.sleep(0.01)
        return None


def stamp_ns(t):
    return t.sec * 1_000_000_000 + t.nanosec


def endpoints(peer):
    """Every endpoint of the other participants: (topic, type, user data, key, kind, qos)."""
    own = str(peer.dp.guid)
    out = []
    for kind in (BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription):
        for s in BuiltinDataReader(peer.dp, kind).take(N=2000):
            if str(s.participant_key) == own:
                continue
            ud = b""
            for p in s.qos:
                if type(p).__name__ == "Userdata":
                    ud = p.data
            out.append((s.topic_name, s.type_name, ud, bytes(s.key.bytes), kind, s.qos))
    return out


def check_discovery(peer, failed, seen):
    eps = endpoints(peer)
    seen["endpoints"] = len(eps)
    types = {}
    for topic, type_, ud, _, kind, qos in eps:
        types.setdefault(topic, set()).add(type_)
        # rmw_qos_profile_parameter_events: reliable and volatile, as rclcpp's
        # writers (a transient-local one would replay stale events).
        if topic == "rt/parameter_events" and kind is BuiltinTopicDcpsPublication:
            seen["parameter_events_writers"] = seen.get("parameter_events_writers", 0) + 1
            if qos[Policy.Durability] != Policy.Durability.Volatile or not isinstance(
                    qos[Policy.Reliability], Policy.Reliability.Reliable):
                failed.append(f"/parameter_events writer QoS {qos}: ROS's is reliable, volatile")
        if not TYPEHASH.match(ud):
            failed.append(f"{topic} ({type_}): USER_DATA {ud!r} is no type hash")
        if topic == "rt/clock" and ud != f"typehash={JAZZY_CLOCK_HASH};".encode():
            failed.append(f"/clock: {ud!r}, Jazzy's Clock hash is {JAZZY_CLOCK_HASH}")
    for topic, ts in types.items():
        if len(ts) != 1:
            failed.append(f"{topic} has {len(ts)} types: {sorted(ts)}")
    seen["clock_types"] = sorted(types.get("rt/clock", []))
    # Every endpoint of the suite is some node's reader or writer.
    infos = peer.reader("ros_discovery_info", ParticipantEntitiesInfo, LATCHED).take(N=100)
    listed = set()
    nodes = set()
    for info in infos:
        for n in info.node_entities_info_seq:
            nodes.add(n.node_name)
            listed.update(bytes(g.data) for g in n.reader_gid_seq)
            listed.update(bytes(g.data) for g in n.writer_gid_seq)
    seen["nodes"] = sorted(nodes)
    unlisted = sorted({topic for topic, _, _, key, _, _ in eps if key not in listed})
    if unlisted:
        failed.append(f"endpoints in no node's ros_discovery_info, on: {unlisted}")


def check_parameters(peer, failed, seen):
    before = len(failed)
    lst = peer.call("fetch_sim/list_parameters", ListRequest, ListReply, prefixes=[], depth=0)
    if lst is None:
        failed.append("list_parameters (Cyclone layout): no reply")
    else:
        seen["parameters_listed"] = len(lst.result.names)
        for name in ("env", "mode", "use_sim_time", "reset_on_goal"):
            if name not in lst.result.names:
                failed.append(f"list_parameters: no {name} in {lst.result.names}")
    got = peer.call("fetch_sim/get_parameters", GetRequest, GetReply, names=["env", "use_sim_time"])
    if got is None or [v.string_value for v in got.values][:1] != ["fetch-reach"] or not got.values[1].bool_value:
        failed.append(f"get_parameters: {got}")
    desc = peer.call("pqm_node/describe_parameters", DescribeRequest, DescribeReply, names=["goal_tolerance_m"])
    if desc is None or len(desc.descriptors) != 1 or desc.descriptors[0].type != 3 or desc.descriptors[0].read_only:
        failed.append(f"describe_parameters: {desc}")
    new = Parameter("goal_tolerance_m", value(3, double_value=0.04))
    ro = Parameter("seed", value(2, integer_value=5))
    st = peer.call("pqm_node/set_parameters", SetRequest, SetReply, parameters=[new, ro])
    if st is None or [r.successful for r in st.results] != [True, False]:
        failed.append(f"set_parameters (a dynamic one set, a read-only one refused): {st}")
    after = peer.call("pqm_node/get_parameters", GetRequest, GetReply, names=["goal_tolerance_m"])
    if after is None or abs(after.values[0].double_value - 0.04) > 1e-12:
        failed.append(f"get_parameters after set: {after}")
    seen["parameter_services"] = "answered" if len(failed) == before else "failed"


def main():
    args = sys.argv[1:]
    timeout = 90.0
    if "--timeout" in args:
        i = args.index("--timeout")
        timeout = float(args[i + 1])
        del args[i: i + 2]
    domain = int(args[0])
    peer = Peer(domain)
    failed = []
    seen = {}
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(64))
    states = peer.reader("rt/pqm/state", State)
    targets = peer.reader("rt/pqm/target", Target)
    clocks = peer.reader("rt/clock", Clock, best_effort)
    joints = peer.reader("rt/joint_states", JointState)
    tf = peer.reader("rt/tf", TFMessage)
    tf_static = peer.reader("rt/tf_static", TFMessage, Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)))
    latched_one = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal,
                      Policy.History.KeepLast(1))
    description = peer.reader("rt/robot_description", String, latched_one)
    markers = peer.reader("rt/pqm/markers", MarkerArray)
    diagnostics = peer.reader("rt/diagnostics", DiagnosticArray)
    rosout = peer.reader("rt/rosout", Log, Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1000)))
    # Created now, so that the nodes' entries have arrived when checked.
    peer.reader("ros_discovery_info", ParticipantEntitiesInfo, LATCHED)
    goal_w = DataWriter(peer.dp, Topic(peer.dp, "rt/pqm/goal", Goal), qos=Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)))

    log = {"states": [], "targets": [], "clocks": [], "joints": 0, "tf": [], "markers": set(), "static": [],
           "other_stamps": [], "static_msg": [], "tf_by_stamp": {}, "joints_by_stamp": {}, "urdf": ""}

    def drain():
        log["states"] += states.take(N=512)
        log["targets"] += targets.take(N=512)
        log["clocks"] += [stamp_ns(c.clock) for c in clocks.take(N=512)]
        for j in joints.take(N=512):
            log["joints"] += 1
            log["joint_names"] = list(j.name)
            log["joints_by_stamp"][stamp_ns(j.header.stamp)] = dict(zip(j.name, j.position))
        for m in tf.take(N=512):
            log["tf"] += [(t.header.frame_id, t.child_frame_id) for t in m.transforms]
            if m.transforms:
                log["tf_by_stamp"][stamp_ns(m.transforms[0].header.stamp)] = list(m.transforms)
        for m in tf_static.take(N=4):
            log["static"] = [(t.header.frame_id, t.child_frame_id) for t in m.transforms]
            log["static_msg"] = list(m.transforms)
        for m in description.take(N=4):
            log["urdf"] = m.data
        for m in markers.take(N=64):
            log["markers"].update(mk.ns for mk in m.markers)
            log["other_stamps"] += [("markers", stamp_ns(mk.header.stamp)) for mk in m.markers]
        for d in diagnostics.take(N=64):
            log["other_stamps"].append(("diagnostics/" + ",".join(st.name for st in d.status),
                                        stamp_ns(d.header.stamp)))
        for line in rosout.take(N=256):
            log["other_stamps"].append(("rosout/" + line.name, stamp_ns(line.stamp)))

    # 1. The idle robot, before any goal.
    end = time.time() + 6.0
    while time.time() < end:
        drain()
        time.sleep(0.02)
    idle = [s for s in log["states"] if s.episode == 0]
    seen["idle"] = {"states": len(idle), "clocks": len(log["clocks"]), "joint_states": log["joints"],
                    "tf": len(log["tf"])}
    if len(idle) < 20 or len(log["clocks"]) < 20 or log["joints"] < 20 or len(log["tf"]) < 20:
        failed.append(f"the idle robot publishes too little in 6 s: {seen['idle']}")
    if len(idle) != len(log["states"]):
        failed.append("states of an episode before any goal")
    if ("world", "gripper") not in log["tf"]:
        failed.append(f"/tf: no world -> gripper in {sorted(set(log['tf']))[:6]}")
    if sorted(p for p in log["static"] if p[0] == "world") != [("world", "base_link"), ("world", "table")]:
        failed.append(f"/tf_static: {log['static']}")
    names = log.get("joint_names", [])
    if "shoulder_pan_joint" not in names or any(":" in n or n.startswith("slide") for n in names):
        failed.append(f"/joint_states names: {names}")

    # 2. Types, hashes, ros_discovery_info; 3. parameters in Cyclone's layout.
    check_discovery(peer, failed, seen)
    check_parameters(peer, failed, seen)

    # 4. Two goals, one after the other, from where the arm is.
    def pursue(values, until):
        goal_w.write(Goal(Time(0, 0), "reach", values))
        episode = None
        while time.time() < until:
            drain()
            mine = [s for s in log["states"] if list(s.desired_goal) and
                    all(abs(a - b) < 1e-5 for a, b in zip(s.desired_goal, values))]
            if mine:
                episode = mine[0].episode
                last = [s for s in mine if s.episode == episode][-1]
                d = sum((a - g) ** 2 for a, g in zip(last.achieved_goal, last.desired_goal)) ** 0.5
                if d < 0.03 and last.step > 5:
                    return episode
            time.sleep(0.02)
        return episode

    deadline = time.time() + timeout
    first = pursue([1.30, 0.80, 0.55], min(deadline, time.time() + 30))
    second = pursue([1.25, 0.65, 0.62], min(deadline, time.time() + 30))
    time.sleep(0.5)
    drain()
    seen["episodes"] = [first, second]
    if first is None or second is None or first == second:
        failed.append(f"two goals, two episodes: got {first}, {second}")
    else:
        ep1 = [s for s in log["states"] if s.episode == first]
        ep2 = [s for s in log["states"] if s.episode == second]
        g1, g2 = ep1[-1].observation[:3], ep2[0].observation[:3]
        moved = sum((a - b) ** 2 for a, b in zip(g1, g2)) ** 0.5
        seen["gripper_moved_between_goals_m"] = round(moved, 4)
        if moved > 0.03:
            failed.append(f"the second goal started {moved:.3f} m from where the first left the arm (a reset?)")
    c = log["clocks"]
    backwards = sum(1 for a, b in zip(c, c[1:]) if b < a)
    s_stamps = [stamp_ns(s.header.stamp) for s in log["states"]]
    s_back = sum(1 for a, b in zip(s_stamps, s_stamps[1:]) if b < a)
    seen["clock"] = {"samples": len(c), "backwards": backwards, "state_stamps_backwards": s_back,
                     "first_s": c[0] / 1e9 if c else None, "last_s": c[-1] / 1e9 if c else None}
    if backwards or s_back or len(c) < 50:
        failed.append(f"/clock or state stamps went back: {seen['clock']}")
    by_step = {(s.episode, s.step): stamp_ns(s.header.stamp) for s in log["states"]}
    pairs = [(by_step.get((t.episode, t.step)), stamp_ns(t.header.stamp)) for t in log["targets"]
             if t.episode in (first, second)]
    matched = [p for p in pairs if p[0] is not None]
    unequal = [p for p in matched if p[0] != p[1]]
    seen["targets"] = {"answered": len(pairs), "paired": len(matched), "stamp_differs": len(unequal)}
    if len(matched) < 10 or unequal:
        failed.append(f"target stamps vs their states' stamps: {seen['targets']}")
    # Simulation time everywhere: no stamp beyond the latest /clock (wall
    # time would be ~1.8e18 ns), and some after the first second of it.
    latest = max(c) if c else 0
    wall = sorted({w for w, t in log["other_stamps"] if t > latest + 1_000_000_000})
    seen["other_stamps"] = {"seen": len(log["other_stamps"]), "beyond_clock": wall,
                            "sources": sorted({w for w, _ in log["other_stamps"]})}
    if wall or not any(t > 1_000_000_000 for _, t in log["other_stamps"]):
        failed.append(f"stamps not in simulation time: {seen['other_stamps']}")
    robot_tf.check(log["urdf"], log["static_msg"], log["tf_by_stamp"], log["joints_by_stamp"], failed, seen)
    seen["marker_namespaces"] = sorted(log["markers"])
    for ns in ("goal", "target/reach"):
        if ns not in log["markers"]:
            failed.append(f"/pqm/markers: no {ns} in {sorted(log['markers'])}")

    # 5. ~/reset.
    r = peer.call("fetch_sim/reset", TriggerRequest, TriggerReply, structure_needs_at_least_one_member=0)
    seen["reset"] = None if r is None else {"success": r.success, "message": r.message}
    if r is None or not r.success or not r.message.startswith("new scene"):
        failed.append(f"~/reset: {seen['reset']}")

    seen["failed"] = failed
    print(json.dumps(seen))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
