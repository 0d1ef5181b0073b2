"""The goal action /pqm/achieve_goal as an rclpy action client on
rmw_cyclonedds uses it, with Eclipse Cyclone DDS as the client: requests
and replies in Cyclone's layout (a {uint64 guid, int64 seq} header before
the payload) on rq/.../_action/{send_goal,get_result,cancel_goal}Request,
feedback and the transient-local status on rt/.../_action/{feedback,status}.
The suite (fetch_sim serving reach, aimer_node, pqm_node on the reach
checkpoint) runs with RMW_IMPLEMENTATION=rmw_cyclonedds_cpp. Checked:

- a goal reached: accepted, feedback every step (steps 1, 2, 3, ... without
  gaps) with falling distance, result SUCCEEDED with success true, code NONE;
- a goal preempted by a second: the first ends ABORTED with PREEMPTED, the
  second SUCCEEDED;
- a cancel: return code NONE naming the goal, the result CANCELED, and the
  arm's velocity near zero 0.6 s after (the idle states' gripper velocity);
- an unknown task (UNKNOWN_TASK) and a NaN goal (BAD_GOAL) refused at once
  (accepted false), each with its code and reason through get_result;
- a late get_result (after the goal ended) answered with the same result;
  a cancel of an ended goal answered GOAL_TERMINATED, of an unknown one
  UNKNOWN_GOAL_ID;
- a late joiner's status reader gets every accepted goal's final status.

Prints one JSON line of what was seen and the failed checks; exits 0 when
none failed.

Usage: action_client.py DOMAIN_ID [--timeout S]
"""

import json
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(__file__))
from cyclone_peer import State, Time  # noqa: E402  (sets CYCLONEDDS_URI first)
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float32, float64, int8, int64, sequence, uint8, uint32, uint64  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader, InvalidSample  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

ACTION = "pqm/achieve_goal/_action/"
PKG = "pqm_msgs::action::dds_::AchieveGoal_"

# action_msgs/GoalStatus values, CancelGoal return codes, AchieveGoal codes.
ACCEPTED, EXECUTING, CANCELING, SUCCEEDED, CANCELED, ABORTED = 1, 2, 3, 4, 5, 6
ERROR_NONE, ERROR_REJECTED, ERROR_UNKNOWN_GOAL_ID, ERROR_GOAL_TERMINATED = 0, 1, 2, 3
NONE, UNKNOWN_TASK, BAD_GOAL, TIMEOUT, PREEMPTED, CANCELED_CODE = 0, 1, 2, 3, 4, 5


@dataclass
class UUID(IdlStruct, typename="unique_identifier_msgs::msg::dds_::UUID_"):
    uuid: array[uint8, 16]


@dataclass
class GoalInfo(IdlStruct, typename="action_msgs::msg::dds_::GoalInfo_"):
    goal_id: UUID
    stamp: Time


@dataclass
class GoalStatus(IdlStruct, typename="action_msgs::msg::dds_::GoalStatus_"):
    goal_info: GoalInfo
    status: int8


@dataclass
class GoalStatusArray(IdlStruct, typename="action_msgs::msg::dds_::GoalStatusArray_"):
    status_list: sequence[GoalStatus]


@dataclass
class AchieveGoalGoal(IdlStruct, typename=PKG + "Goal_"):
    task: str
    values: sequence[float64]
    tolerance: float64
    timeout_s: float64


@dataclass
class AchieveGoalResult(IdlStruct, typename=PKG + "Result_"):
    success: bool
    error_code: uint8
    distance: float64
    steps: uint32
    message: str


@dataclass
class AchieveGoalFeedback(IdlStruct, typename=PKG + "Feedback_"):
    distance: float64
    steps_to_go: float32
    step: uint32
    achieved: sequence[float64]


@dataclass
class SendGoalRequest(IdlStruct, typename=PKG + "SendGoal_Request_"):
    guid: uint64
    seq: int64
    goal_id: UUID
    goal: AchieveGoalGoal


@dataclass
class SendGoalResponse(IdlStruct, typename=PKG + "SendGoal_Response_"):
    guid: uint64
    seq: int64
    accepted: bool
    stamp: Time


@dataclass
class GetResultRequest(IdlStruct, typename=PKG + "GetResult_Request_"):
    guid: uint64
    seq: int64
    goal_id: UUID


@dataclass
class GetResultResponse(IdlStruct, typename=PKG + "GetResult_Response_"):
    guid: uint64
    seq: int64
    status: int8
    result: AchieveGoalResult


@dataclass
class FeedbackMessage(IdlStruct, typename=PKG + "FeedbackMessage_"):
    goal_id: UUID
    feedback: AchieveGoalFeedback


@dataclass
class CancelRequest(IdlStruct, typename="action_msgs::srv::dds_::CancelGoal_Request_"):
    guid: uint64
    seq: int64
    goal_info: GoalInfo


@dataclass
class CancelResponse(IdlStruct, typename="action_msgs::srv::dds_::CancelGoal_Response_"):
    guid: uint64
    seq: int64
    return_code: int8
    goals_canceling: sequence[GoalInfo]


RELIABLE = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(64))
STATUS_QOS = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal,
                 Policy.History.KeepLast(1))
CLIENT_GUID = 0x5051_4D00_AC71_0001


def valid(samples):
    """The samples that carry data (a writer that went away gives an
    InvalidSample, e.g. after a managed node's cleanup)."""
    return [x for x in samples if not isinstance(x, InvalidSample)]


def new_id():
    return UUID(list(uuid.uuid4().bytes))


class ActionClient:
    """The three services and the feedback topic, as rclpy's ActionClient."""

    def __init__(self, dp, guid=CLIENT_GUID):
        self.dp = dp
        self.guid = guid
        self.seq = 0
        self.services = {}
        for name, req, rep in [("send_goal", SendGoalRequest, SendGoalResponse),
                               ("get_result", GetResultRequest, GetResultResponse),
                               ("cancel_goal", CancelRequest, CancelResponse)]:
            w = DataWriter(dp, Topic(dp, f"rq/{ACTION}{name}Request", req), qos=RELIABLE)
            r = DataReader(dp, Topic(dp, f"rr/{ACTION}{name}Reply", rep), qos=RELIABLE)
            self.services[name] = (w, r, req)
        self.feedback = DataReader(dp, Topic(dp, f"rt/{ACTION}feedback", FeedbackMessage), qos=RELIABLE)
        self.replies = []
        self.feedbacks = []

    def wait_for_server(self, timeout):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if all(len(w.get_matched_subscriptions()) > 0 and len(r.get_matched_publications()) > 0
                   for w, r, _ in self.services.values()):
                return True
            time.sleep(0.1)
        return False

    def send(self, service, **fields):
        """Sends one request; its sequence number."""
        w, _, req = self.services[service]
        self.seq += 1
        w.write(req(guid=self.guid, seq=self.seq, **fields))
        return self.seq

    def reply(self, service, seq, timeout):
        _, r, _ = self.services[service]
        deadline = time.time() + timeout
        while time.time() < deadline:
            self.drain()
            for x in valid(r.take(N=16)):
                if x.guid == self.guid:
                    self.replies.append((service, x))
            for s, x in self.replies:
                if s == service and x.seq == seq:
                    return x
            time.sleep(0.005)
        return None

    def drain(self):
        self.feedbacks += [(bytes(f.goal_id.uuid), f.feedback) for f in valid(self.feedback.take(N=256))]

    def goal(self, task, values, tolerance=0.0, timeout_s=0.0):
        """Sends a goal and asks for its result at once (as rclpy does on
        acceptance); (goal id, accepted, result request seq)."""
        gid = new_id()
        seq = self.send("send_goal", goal_id=gid,
                        goal=AchieveGoalGoal(task, list(values), tolerance, timeout_s))
        r = self.reply("send_goal", seq, 10.0)
        result_seq = self.send("get_result", goal_id=gid)
        return gid, (None if r is None else r.accepted), result_seq

    def result(self, result_seq, timeout):
        r = self.reply("get_result", result_seq, timeout)
        return None if r is None else (r.status, r.result)

    def feedback_of(self, gid):
        self.drain()
        key = bytes(gid.uuid)
        return [f for k, f in self.feedbacks if k == key]


def summary(status_result):
    if status_result is None:
        return None
    status, r = status_result
    return {"status": status, "success": r.success, "code": r.error_code,
            "distance": None if math.isnan(r.distance) else round(r.distance, 4), "steps": r.steps,
            "message": r.message}


def main():
    args = sys.argv[1:]
    timeout = 60.0
    if "--timeout" in args:
        i = args.index("--timeout")
        timeout = float(args[i + 1])
        del args[i: i + 2]
    dp = DomainParticipant(int(args[0]))
    client = ActionClient(dp)
    states = DataReader(dp, Topic(dp, "rt/pqm/state", State), qos=RELIABLE)
    failed, seen = [], {}
    if not client.wait_for_server(timeout):
        print(json.dumps({"failed": ["no action server matched"]}))
        sys.exit(1)
    time.sleep(0.5)

    # 1. A goal reached, with feedback every step.
    gid, accepted, rs = client.goal("reach", [1.20, 0.60, 0.70], tolerance=0.02)
    res = client.result(rs, 30.0)
    fb = client.feedback_of(gid)
    steps = [f.step for f in fb]
    dist = [f.distance for f in fb]
    seen["reached"] = {"accepted": accepted, "result": summary(res), "feedback_steps": steps[:5] + ["..."] + steps[-3:],
                       "distance_first_last": [round(dist[0], 3), round(dist[-1], 3)] if dist else None}
    if not accepted or res is None or res[0] != SUCCEEDED or not res[1].success or res[1].error_code != NONE:
        failed.append(f"a reachable goal: {seen['reached']}")
    if not steps or steps != list(range(1, len(steps) + 1)) or (res and len(steps) != res[1].steps):
        failed.append(f"feedback not every step: {steps}")
    if len(dist) < 3 or not dist[-1] < dist[0] - 0.1 or dist[-1] > 0.02:
        failed.append(f"feedback distance does not fall to the goal: {dist}")
    if fb and (len(fb[-1].achieved) != 3 or not all(math.isfinite(f.steps_to_go) for f in fb[2:])):
        failed.append(f"feedback achieved / steps_to_go: {fb[-1]}")
    first_id, first_result = gid, res

    # 2. A goal preempted by a second one.
    a, a_ok, a_rs = client.goal("reach", [1.45, 0.95, 0.45], tolerance=0.0001, timeout_s=30.0)
    time.sleep(0.6)
    b, b_ok, b_rs = client.goal("reach", [1.30, 0.75, 0.60])
    ra, rb = client.result(a_rs, 10.0), client.result(b_rs, 30.0)
    seen["preempted"] = {"first": summary(ra), "second": summary(rb), "first_feedback": len(client.feedback_of(a))}
    if not (a_ok and b_ok) or ra is None or ra[0] != ABORTED or ra[1].error_code != PREEMPTED:
        failed.append(f"preemption: the first goal {seen['preempted']}")
    if rb is None or rb[0] != SUCCEEDED or not rb[1].success:
        failed.append(f"preemption: the second goal {seen['preempted']}")

    # 3. A cancel: the arm holds still.
    c, c_ok, c_rs = client.goal("reach", [1.20, 0.95, 0.70], tolerance=0.0001, timeout_s=30.0)
    time.sleep(0.3)
    cseq = client.send("cancel_goal", goal_info=GoalInfo(c, Time(0, 0)))
    cr = client.reply("cancel_goal", cseq, 5.0)
    rc = client.result(c_rs, 5.0)
    time.sleep(0.6)
    states.take(N=1000)
    time.sleep(0.3)
    idle = [s for s in states.take(N=100) if s.episode == 0]
    # Reach observations: gripper position, fingers, gripper velocity (x dt), finger velocity.
    speed = max((math.sqrt(sum(v * v for v in s.observation[5:8])) / 0.04 for s in idle), default=None)
    seen["canceled"] = {"cancel_code": None if cr is None else cr.return_code,
                        "canceling": None if cr is None else len(cr.goals_canceling), "result": summary(rc),
                        "idle_states": len(idle), "gripper_speed_m_s": None if speed is None else round(speed, 4)}
    if cr is None or cr.return_code != ERROR_NONE or len(cr.goals_canceling) != 1 \
            or bytes(cr.goals_canceling[0].goal_id.uuid) != bytes(c.uuid):
        failed.append(f"cancel response: {seen['canceled']}")
    if rc is None or rc[0] != CANCELED or rc[1].error_code != CANCELED_CODE:
        failed.append(f"canceled goal's result: {seen['canceled']}")
    if not idle or speed is None or speed > 0.01:
        failed.append(f"the arm does not hold still after a cancel: {seen['canceled']}")

    # 4. Refused at once, with codes.
    refused = {}
    for label, task, values, code in [("unknown_task", "teleport", [1.3, 0.7, 0.5], UNKNOWN_TASK),
                                      ("nan", "reach", [1.3, float("nan"), 0.5], BAD_GOAL),
                                      ("wrong_length", "reach", [1.3, 0.7], BAD_GOAL)]:
        g, ok, g_rs = client.goal(task, values)
        r = client.result(g_rs, 5.0)
        refused[label] = {"accepted": ok, "result": summary(r)}
        if ok is not False or r is None or r[1].error_code != code or r[1].success or not r[1].message:
            failed.append(f"refusal {label}: {refused[label]}")
    seen["refused"] = refused

    # 5. A late get_result; cancels of an ended and of an unknown goal.
    late = client.result(client.send("get_result", goal_id=first_id), 5.0)
    seen["late_result"] = summary(late)
    if late is None or summary(late) != summary(first_result):
        failed.append(f"late get_result: {seen['late_result']} vs {summary(first_result)}")
    ended = client.reply("cancel_goal", client.send("cancel_goal", goal_info=GoalInfo(first_id, Time(0, 0))), 5.0)
    unknown = client.reply("cancel_goal", client.send("cancel_goal", goal_info=GoalInfo(new_id(), Time(0, 0))), 5.0)
    seen["cancel_codes"] = [None if x is None else x.return_code for x in (ended, unknown)]
    if seen["cancel_codes"] != [ERROR_GOAL_TERMINATED, ERROR_UNKNOWN_GOAL_ID]:
        failed.append(f"cancel of ended / unknown goals: {seen['cancel_codes']}")

    # 6. A late joiner of the status topic.
    status = DataReader(dp, Topic(dp, f"rt/{ACTION}status", GoalStatusArray), qos=STATUS_QOS)
    deadline, got = time.time() + 5.0, None
    while time.time() < deadline and got is None:
        for m in status.take(N=4):
            got = m
        time.sleep(0.05)
    final = {} if got is None else {bytes(s.goal_info.goal_id.uuid): s.status for s in got.status_list}
    want = {bytes(first_id.uuid): SUCCEEDED, bytes(a.uuid): ABORTED, bytes(b.uuid): SUCCEEDED, bytes(c.uuid): CANCELED}
    seen["status_list"] = sorted(final.values())
    if any(final.get(k) != v for k, v in want.items()):
        failed.append(f"late status reader: {seen['status_list']}")

    seen["failed"] = failed
    print(json.dumps(seen))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
