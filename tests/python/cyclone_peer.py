"""A foreign ROS 2 middleware as the user: Eclipse Cyclone DDS (the DDS
under rmw_cyclonedds) publishes a goal on rt/pqm/goal with the type name
pqm_msgs::msg::dds_::Goal_ exactly as a ROS 2 node would, waits for the
aimer's target for it, and follows /pqm/state until the arm reaches the
goal; it also decodes /pqm/action, /clock, /rosout (the nodes' log lines,
as rqt_console reads them) and /diagnostics. Prints one JSON summary line
and exits 0 when every check passed.

Usage: cyclone_peer.py DOMAIN_ID TASK X Y Z [--timeout S]
"""

import json
import os
import sys
import time
from dataclasses import dataclass

os.environ.setdefault(
    "CYCLONEDDS_URI",
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='lo'/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address='127.0.0.1'/>"
    "</Peers><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>"
    "</Discovery></Domain></CycloneDDS>",
)

from cyclonedds.core import Qos, Policy  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32, uint64  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Goal(IdlStruct, typename="pqm_msgs::msg::dds_::Goal_"):
    stamp: Time
    task: str
    values: sequence[float64]


@dataclass
class State(IdlStruct, typename="pqm_msgs::msg::dds_::State_"):
    header: Header
    episode: uint64
    step: uint32
    observation: sequence[float32]
    achieved_goal: sequence[float32]
    desired_goal: sequence[float32]
    explore: bool


@dataclass
class Target(IdlStruct, typename="pqm_msgs::msg::dds_::Target_"):
    header: Header
    task: str
    goal: sequence[float32]
    episode: uint64
    step: uint32
    target_state: sequence[float32]
    steps_to_go: float32


@dataclass
class Action(IdlStruct, typename="pqm_msgs::msg::dds_::Action_"):
    header: Header
    episode: uint64
    step: uint32
    action: sequence[float32]
    steps_to_go: float32
    weights_version: uint64


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
class Log(IdlStruct, typename="rcl_interfaces::msg::dds_::Log_"):
    stamp: Time
    level: uint8
    name: str
    msg: str
    file: str
    function: str
    line: uint32


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


def main():
    args = sys.argv[1:]
    timeout = 60.0
    if "--timeout" in args:
        i = args.index("--timeout")
        timeout = float(args[i + 1])
        del args[i : i + 2]
    domain, task, values = int(args[0]), args[1], [float(v) for v in args[2:5]]
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(16))
    latched = Qos(
        Policy.Reliability.Reliable(1_000_000_000),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    goal_w = DataWriter(dp, Topic(dp, "rt/pqm/goal", Goal), qos=latched)
    readers = {
        name: DataReader(dp, Topic(dp, topic, t), qos=qos)
        for name, topic, t, qos in [
            ("target", "rt/pqm/target", Target, reliable),
            ("state", "rt/pqm/state", State, reliable),
            ("action", "rt/pqm/action", Action, reliable),
            ("clock", "rt/clock", Clock, Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))),
            ("rosout", "rt/rosout", Log, Qos(
                Policy.Reliability.Reliable(1_000_000_000),
                Policy.Durability.TransientLocal,
                Policy.History.KeepLast(1000),
            )),
            ("diagnostics", "rt/diagnostics", DiagnosticArray, reliable),
        ]
    }
    now = time.time()
    goal = Goal(Time(int(now), int((now % 1) * 1e9)), task, values)
    deadline = time.time() + timeout
    result = {"target": None, "reached_step": None, "actions": 0, "clocks": 0, "states": 0, "min_distance": None,
              "rosout_names": [], "rosout_lines": 0, "diagnostics_names": []}
    last_pub = 0.0
    while time.time() < deadline:
        if result["target"] is None and time.time() - last_pub > 0.5:
            goal_w.write(goal)
            last_pub = time.time()
        for t in readers["target"].take(N=64):
            if t.task == task and all(abs(a - b) < 1e-5 for a, b in zip(t.goal, values)):
                result["target"] = {"goal": list(t.goal), "target_state": list(t.target_state), "steps_to_go": t.steps_to_go}
        result["actions"] += len(readers["action"].take(N=256))
        result["clocks"] += len(readers["clock"].take(N=256))
        for line in readers["rosout"].take(N=256):
            result["rosout_lines"] += 1
            if line.name not in result["rosout_names"]:
                result["rosout_names"].append(line.name)
        for a in readers["diagnostics"].take(N=64):
            for st in a.status:
                if st.name not in result["diagnostics_names"]:
                    result["diagnostics_names"].append(st.name)
        for s in readers["state"].take(N=256):
            result["states"] += 1
            if result["target"] is None or any(abs(a - b) > 1e-5 for a, b in zip(s.desired_goal, values)):
                continue
            d = sum((a - g) ** 2 for a, g in zip(s.achieved_goal, s.desired_goal)) ** 0.5
            result["min_distance"] = d if result["min_distance"] is None else min(d, result["min_distance"])
            if d < 0.05 and result["reached_step"] is None:
                result["reached_step"] = s.step
        heard = len(result["rosout_names"]) >= 3 and len(result["diagnostics_names"]) >= 3
        if result["reached_step"] is not None and result["actions"] > 0 and result["clocks"] > 0 and heard:
            break
        time.sleep(0.01)
    ok = (result["target"] is not None and result["reached_step"] is not None and result["actions"] > 0
          and result["clocks"] > 0 and len(result["rosout_names"]) >= 3 and len(result["diagnostics_names"]) >= 3)
    result["ok"] = ok
    print(json.dumps(result))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
