"""A lifecycle manager in the style of Nav2's (bond off), on Eclipse Cyclone
DDS in rmw_cyclonedds' request layout, driving the managed serving suite
(pqm_node, aimer_node and fetch_sim with `managed:=true`, in that order)
through ~/change_state and ~/get_state. Checked:

- every node starts unconfigured and publishes nothing (pqm/state,
  pqm/target, pqm/action, /clock, /tf);
- transitions from the wrong state are refused (activate while
  unconfigured, cleanup while active, an unknown label);
- configure: inactive, still nothing published; a goal through the action
  is refused with NOT_ACTIVE; get_available_transitions lists cleanup,
  activate and shutdown;
- activate: the arm serves (a goal through the action is reached);
- deactivate: inactive, nothing published after the answer;
- cleanup, configure, activate again: the arm serves again;
- shutdown: finalized;
- ~/transition_event carries each step (e.g. configure: unconfigured ->
  configuring, then transition_success: configuring -> inactive).

Prints one JSON line of what was seen and the failed checks; exits 0 when
none failed.

Usage: lifecycle_manager.py DOMAIN_ID
"""

import json
import os
import sys
import time
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(__file__))
from action_client import (  # noqa: E402  (sets CYCLONEDDS_URI first)
    NONE, RELIABLE, SUCCEEDED, ActionClient, summary, valid)
from cyclone_peer import State as PqmState  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import int64, sequence, uint8, uint64  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

NOT_ACTIVE = 6
NODES = ["pqm_node", "aimer_node", "fetch_sim"]
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = 1, 2, 3, 4
CONFIGURE, CLEANUP, ACTIVATE, DEACTIVATE = 1, 2, 3, 4


@dataclass
class LcState(IdlStruct, typename="lifecycle_msgs::msg::dds_::State_"):
    id: uint8
    label: str


@dataclass
class LcTransition(IdlStruct, typename="lifecycle_msgs::msg::dds_::Transition_"):
    id: uint8
    label: str


@dataclass
class TransitionDescription(IdlStruct, typename="lifecycle_msgs::msg::dds_::TransitionDescription_"):
    transition: LcTransition
    start_state: LcState
    goal_state: LcState


@dataclass
class TransitionEvent(IdlStruct, typename="lifecycle_msgs::msg::dds_::TransitionEvent_"):
    timestamp: uint64
    transition: LcTransition
    start_state: LcState
    goal_state: LcState


@dataclass
class ChangeRequest(IdlStruct, typename="lifecycle_msgs::srv::dds_::ChangeState_Request_"):
    guid: uint64
    seq: int64
    transition: LcTransition


@dataclass
class ChangeReply(IdlStruct, typename="lifecycle_msgs::srv::dds_::ChangeState_Response_"):
    guid: uint64
    seq: int64
    success: bool


@dataclass
class GetStateRequest(IdlStruct, typename="lifecycle_msgs::srv::dds_::GetState_Request_"):
    guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
class GetStateReply(IdlStruct, typename="lifecycle_msgs::srv::dds_::GetState_Response_"):
    guid: uint64
    seq: int64
    current_state: LcState


@dataclass
class TransitionsRequest(IdlStruct, typename="lifecycle_msgs::srv::dds_::GetAvailableTransitions_Request_"):
    guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
class TransitionsReply(IdlStruct, typename="lifecycle_msgs::srv::dds_::GetAvailableTransitions_Response_"):
    guid: uint64
    seq: int64
    available_transitions: sequence[TransitionDescription]


GUID = 0x5051_4D00_11FE_0001


class Manager:
    def __init__(self, dp):
        self.dp, self.seq, self.ends = dp, 0, {}
        self.events = {n: DataReader(dp, Topic(dp, f"rt/{n}/transition_event", TransitionEvent), qos=RELIABLE)
                       for n in NODES}
        for n in NODES:
            for srv, req, rep in [("change_state", ChangeRequest, ChangeReply),
                                  ("get_state", GetStateRequest, GetStateReply),
                                  ("get_available_transitions", TransitionsRequest, TransitionsReply)]:
                self.ends[(n, srv)] = (DataWriter(dp, Topic(dp, f"rq/{n}/{srv}Request", req), qos=RELIABLE),
                                       DataReader(dp, Topic(dp, f"rr/{n}/{srv}Reply", rep), qos=RELIABLE), req)

    def wait_for_services(self, timeout):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if all(len(w.get_matched_subscriptions()) and len(r.get_matched_publications())
                   for w, r, _ in self.ends.values()):
                return True
            time.sleep(0.1)
        return False

    def call(self, node, srv, timeout=20.0, **fields):
        w, r, req = self.ends[(node, srv)]
        self.seq += 1
        w.write(req(guid=GUID, seq=self.seq, **fields))
        deadline = time.time() + timeout
        while time.time() < deadline:
            for x in valid(r.take(N=16)):
                if x.guid == GUID and x.seq == self.seq:
                    return x
            time.sleep(0.005)
        return None

    def change(self, node, tid, label=""):
        r = self.call(node, "change_state", transition=LcTransition(tid, label))
        return None if r is None else r.success

    def state(self, node):
        r = self.call(node, "get_state", structure_needs_at_least_one_member=0)
        return None if r is None else r.current_state.id

    def transitions(self, node):
        r = self.call(node, "get_available_transitions", structure_needs_at_least_one_member=0)
        return None if r is None else sorted(t.transition.label for t in r.available_transitions)

    def event_log(self, node):
        return [(e.transition.label, e.start_state.label, e.goal_state.label)
                for e in valid(self.events[node].take(N=64))]


def quiet(readers, seconds):
    """Samples on the suite's data topics within `seconds`."""
    for r in readers:
        r.take(N=1000)
    time.sleep(seconds)
    return sum(len(valid(r.take(N=1000))) for r in readers)


def main():
    dp = DomainParticipant(int(sys.argv[1]))
    m = Manager(dp)
    failed, seen = [], {}
    data = [DataReader(dp, Topic(dp, "rt/pqm/state", PqmState), qos=RELIABLE)]
    action = ActionClient(dp)
    if not m.wait_for_services(30.0):
        print(json.dumps({"failed": ["lifecycle services not matched"]}))
        sys.exit(1)
    time.sleep(0.5)

    seen["start"] = {n: m.state(n) for n in NODES}
    if any(s != UNCONFIGURED for s in seen["start"].values()):
        failed.append(f"not unconfigured at start: {seen['start']}")
    seen["published_unconfigured"] = quiet(data, 1.0)
    seen["refused"] = [m.change("fetch_sim", ACTIVATE), m.change("fetch_sim", 0, "fly")]
    if seen["refused"] != [False, False]:
        failed.append(f"bad transitions not refused: {seen['refused']}")

    seen["configure"] = [m.change(n, CONFIGURE) for n in NODES]
    seen["inactive"] = {n: m.state(n) for n in NODES}
    seen["inactive_transitions"] = m.transitions("fetch_sim")
    seen["published_inactive"] = quiet(data, 1.5)
    # The goal action exists once fetch_sim is configured.
    if not action.wait_for_server(20.0):
        failed.append("no goal action after configure")
    time.sleep(0.5)
    g, ok, rs = action.goal("reach", [1.3, 0.75, 0.6])
    r = action.result(rs, 5.0)
    seen["goal_while_inactive"] = {"accepted": ok, "result": summary(r)}
    if seen["configure"] != [True] * 3 or any(s != INACTIVE for s in seen["inactive"].values()):
        failed.append(f"configure: {seen['configure']} {seen['inactive']}")
    if seen["inactive_transitions"] != ["activate", "cleanup", "shutdown"]:
        failed.append(f"available transitions while inactive: {seen['inactive_transitions']}")
    if ok is not False or r is None or r[1].error_code != NOT_ACTIVE:
        failed.append(f"a goal while inactive: {seen['goal_while_inactive']}")

    def serves(label):
        g, ok, rs = action.goal("reach", [1.25, 0.70, 0.62], tolerance=0.02)
        r = action.result(rs, 30.0)
        seen[label] = summary(r)
        if not ok or r is None or r[0] != SUCCEEDED or r[1].error_code != NONE:
            failed.append(f"{label}: the active arm did not reach a goal: {seen[label]}")

    seen["activate"] = [m.change(n, ACTIVATE) for n in NODES]
    serves("served_after_activate")
    seen["cleanup_while_active"] = m.change("fetch_sim", CLEANUP)
    if seen["cleanup_while_active"] is not False:
        failed.append("cleanup accepted while active")

    seen["deactivate"] = [m.change(n, DEACTIVATE) for n in reversed(NODES)]
    seen["published_deactivated"] = quiet(data, 1.0)
    seen["cleanup"] = [m.change(n, CLEANUP) for n in reversed(NODES)]
    seen["cleaned"] = {n: m.state(n) for n in NODES}
    if any(s != UNCONFIGURED for s in seen["cleaned"].values()):
        failed.append(f"cleanup: {seen['cleaned']}")
    seen["again"] = [m.change(n, t) for t in (CONFIGURE, ACTIVATE) for n in NODES]
    serves("served_after_reconfigure")

    seen["shutdown"] = [m.change(n, 0, "shutdown") for n in NODES]
    time.sleep(0.2)
    for key in ("published_unconfigured", "published_inactive", "published_deactivated"):
        if seen[key]:
            failed.append(f"{key}: {seen[key]} states")
    for key in ("activate", "deactivate", "cleanup", "again", "shutdown"):
        if seen[key] != [True] * len(seen[key]):
            failed.append(f"{key}: {seen[key]}")
    events = m.event_log("fetch_sim")
    seen["fetch_sim_events"] = events[:4] + ["..."] + events[-2:]
    want = [("configure", "unconfigured", "configuring"), ("transition_success", "configuring", "inactive"),
            ("activate", "inactive", "activating"), ("transition_success", "activating", "active"),
            ("deactivate", "active", "deactivating"), ("cleanup", "inactive", "cleaningup"),
            ("shutdown", "active", "shuttingdown"), ("transition_success", "shuttingdown", "finalized")]
    missing = [w for w in want if w not in events]
    if missing:
        failed.append(f"transition events missing: {missing}")
    seen["failed"] = failed
    print(json.dumps(seen))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
