"""One soak client of the served one arm, on Eclipse Cyclone DDS (the suite
on rmw_cyclonedds' service layout, RMW_IMPLEMENTATION=rmw_cyclonedds_cpp,
as an rclpy client there would need): sends
goals of mixed tasks at a steady pace, alternating /pqm/goal and the goal
action /pqm/achieve_goal (Cyclone's request layout), and checks that every
goal is answered: each one gets a target from its task's aimer (task and
values equal), each action goal an accepted reply and a result (any
terminal status: a later goal preempts it) or an explicit refusal; a few
deliberately bad action goals must be refused with BAD_GOAL.

Prints one JSON line: goals sent per path, what was lost (with why), the
goal-to-first-target latency (p50, p99, max in ms) per path and the
results' statuses; exits 0 when nothing was lost.

Usage: goal_soak.py DOMAIN_ID --goals N [--period S] [--seed K]
       [--tasks reach,push,pick_and_place,lift] [--answer-timeout S]
"""

import argparse
import json
import os
import random
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from action_client import (  # noqa: E402  (sets CYCLONEDDS_URI first)
    RELIABLE, ActionClient, AchieveGoalGoal, new_id, valid)
from cyclone_peer import Goal, Target, Time  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

BAD_GOAL = 2
TERMINAL = {4, 5, 6}  # SUCCEEDED, CANCELED, ABORTED
TABLE_Z = 0.42470


def goal_values(task, rng):
    """A reachable goal of `task`, inside the suite's workspace."""
    x, y = rng.uniform(1.2, 1.45), rng.uniform(0.6, 0.9)
    if task == "reach":
        return [x, y, rng.uniform(0.45, 0.75)]
    if task == "push":
        return [x, y, TABLE_Z]
    if task == "pick_and_place":
        return [x, y, TABLE_Z + rng.choice([0.0, rng.uniform(0.05, 0.3)])]
    if task == "lift":
        return [TABLE_Z + rng.uniform(0.03, 0.3)]
    raise ValueError(task)


def f32(values):
    import struct
    return [struct.unpack("f", struct.pack("f", v))[0] for v in values]


def percentile(xs, p):
    if not xs:
        return None
    xs = sorted(xs)
    return round(xs[min(len(xs) - 1, int(round((len(xs) - 1) * p)))] * 1000, 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("domain", type=int)
    ap.add_argument("--goals", type=int, required=True)
    ap.add_argument("--period", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tasks", default="reach,push,pick_and_place,lift")
    ap.add_argument("--answer-timeout", type=float, default=15.0)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    tasks = args.tasks.split(",")
    dp = DomainParticipant(args.domain)
    # Each client its own request identity (Cyclone's layout names the client in the header).
    action = ActionClient(dp, guid=0x5051_4D00_50A4_0000 + args.seed)
    goal_w = DataWriter(dp, Topic(dp, "rt/pqm/goal", Goal), qos=Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)))
    # Every target is looked at (four aimers at 25 Hz): a deep history.
    targets = DataReader(dp, Topic(dp, "rt/pqm/target", Target), qos=Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(100_000)))
    if not action.wait_for_server(60.0):
        print(json.dumps({"lost": ["no goal action server"]}))
        sys.exit(1)
    deadline = time.time() + 30
    while not goal_w.get_matched_subscriptions() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)

    sent = []  # dicts: path, task, values, sent_at, first_target, accepted, result_seq, result
    results = {}  # get_result seq -> (status, error_code)
    t0 = time.time()

    def drain():
        now = time.time()
        for t in valid(targets.take(N=512)):
            g = list(t.goal)
            for s in sent:
                if s["first_target"] is None and s["task"] == t.task and s["f32"] == g:
                    s["first_target"] = now - s["sent_at"]
        _, r, _ = action.services["get_result"]
        for x in valid(r.take(N=64)):
            if x.guid == action.guid:
                results[x.seq] = (x.status, x.result.error_code)
        for s in sent:
            if s["result"] is None and s["result_seq"] in results:
                s["result"] = results[s["result_seq"]]

    for i in range(args.goals):
        while time.time() < t0 + i * args.period:
            drain()
            time.sleep(0.01)
        task = rng.choice(tasks)
        values = goal_values(task, rng)
        bad = i % 10 == 9  # every tenth goal through the action is malformed
        path = "action" if i % 2 == 1 else "topic"
        entry = {"i": i, "path": path, "task": task, "values": values, "f32": f32(values),
                 "sent_at": time.time(), "first_target": None, "accepted": None, "result_seq": None,
                 "result": None, "bad": bad and path == "action"}
        # Listed before it is sent: a target that comes while the action's
        # reply is awaited (drained then) is this goal's.
        sent.append(entry)
        if path == "topic":
            goal_w.write(Goal(Time(0, 0), task, values))
        else:
            if entry["bad"]:
                values = values[:-1] + [float("nan")]
            gid = new_id()
            seq = action.send("send_goal", goal_id=gid, goal=AchieveGoalGoal(task, values, 0.0, 0.0))
            r = action.reply("send_goal", seq, 5.0)
            drain()
            entry["accepted"] = None if r is None else r.accepted
            entry["result_seq"] = action.send("get_result", goal_id=gid)

    # The last answers.
    end = time.time() + args.answer_timeout
    while time.time() < end:
        drain()
        pending = [s for s in sent if (not s["bad"] and s["first_target"] is None)
                   or (s["path"] == "action" and s["result"] is None)]
        if not pending:
            break
        time.sleep(0.02)

    lost = []
    for s in sent:
        why = []
        if s["bad"]:
            if s["accepted"] is not False or s["result"] is None or s["result"][1] != BAD_GOAL:
                why.append(f"bad goal not refused with BAD_GOAL: accepted={s['accepted']} result={s['result']}")
        else:
            if s["first_target"] is None:
                why.append("no target")
            if s["path"] == "action":
                if s["accepted"] is not True:
                    why.append(f"accepted={s['accepted']}")
                if s["result"] is None or s["result"][0] not in TERMINAL:
                    why.append(f"result={s['result']}")
        if why:
            lost.append({"i": s["i"], "path": s["path"], "task": s["task"], "why": why})
    latency = {p: [s["first_target"] for s in sent if s["path"] == p and s["first_target"] is not None]
               for p in ("topic", "action")}
    statuses = {}
    for s in sent:
        if s["path"] == "action" and s["result"]:
            key = f"{s['result'][0]}/{s['result'][1]}"
            statuses[key] = statuses.get(key, 0) + 1
    out = {
        "sent": {p: sum(1 for s in sent if s["path"] == p) for p in ("topic", "action")},
        "bad_sent": sum(1 for s in sent if s["bad"]),
        "lost": lost,
        "first_target_ms": {p: {"n": len(v), "p50": percentile(v, 0.5), "p99": percentile(v, 0.99),
                                "max": percentile(v, 1.0)} for p, v in latency.items()},
        "results_status_code": statuses,
        "wall_s": round(time.time() - t0, 1),
    }
    print(json.dumps(out))
    sys.exit(1 if lost else 0)


if __name__ == "__main__":
    main()
