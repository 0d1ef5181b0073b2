"""Reads a rosbag2 bag with an independent reader (the `rosbags` package)
and reports what it holds, for tests/bag.rs.

  bag_check.py read BAG
    Every message deserialized with the type the bag itself defines
    (typestore built from the bag's embedded `ros2msg` schemas only), each
    type's REP 2011 hash recomputed from that definition, metadata.yaml's
    counts against the messages actually in the MCAP file, log times per
    topic. Prints one JSON line.

  bag_check.py forge BAG
    Writes a bag (rosbags' writer) whose /pqm/goal is a `pqm_msgs/msg/Goal`
    of another definition than pqm's, to check that it is refused.
"""

import json
import sys
from pathlib import Path

import numpy as np

from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def read(path):
    store = get_typestore(Stores.EMPTY)
    out = {"topics": {}, "errors": []}
    with Reader(Path(path)) as reader:
        types = {}
        for c in reader.connections:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(types)
        meta = {c.topic: c.msgcount for c in reader.connections}
        for c in reader.connections:
            out["topics"][c.topic] = {
                "type": c.msgtype,
                "metadata_count": meta[c.topic],
                "count": 0,
                "hash_in_bag": c.digest,
                "hash_of_definition": store.hash_rihs01(c.msgtype),
                "qos": [q.durability.name.lower() for q in c.ext.offered_qos_profiles],
                "backwards": 0,
                "first_ns": None,
                "last_ns": None,
            }
        firsts = {}
        targets = []
        for conn, t, raw in reader.messages():
            topic = out["topics"][conn.topic]
            try:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            except Exception as e:  # noqa: BLE001 (report every failure)
                out["errors"].append(f"{conn.topic}: {e}")
                continue
            topic["count"] += 1
            if topic["last_ns"] is not None and t < topic["last_ns"]:
                topic["backwards"] += 1
            topic["first_ns"] = topic["first_ns"] if topic["first_ns"] is not None else t
            topic["last_ns"] = t
            if conn.topic not in firsts:
                firsts[conn.topic] = msg
            if conn.topic == "/pqm/target" and len(targets) < 50:
                targets.append({"step": int(msg.step), "goal": [float(v) for v in msg.goal],
                                "target_state": [float(v) for v in msg.target_state]})
        goal = firsts.get("/pqm/goal")
        out["first_goal"] = list(goal.values) if goal is not None else None
        out["targets"] = targets
        description = firsts.get("/robot_description")
        out["urdf_bytes"] = len(description.data) if description is not None else 0
        out["message_count"] = reader.message_count
        out["duration_ns"] = reader.duration
    print(json.dumps(out))


def forge(path):
    store = get_typestore(Stores.EMPTY)
    # Not pqm's Goal: `values` as float32, `stamp` left out.
    store.register(get_types_from_msg("string task\nfloat32[] values", "pqm_msgs/msg/Goal"))
    goal = store.types["pqm_msgs/msg/Goal"]
    with Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/pqm/goal", "pqm_msgs/msg/Goal", typestore=store)
        msg = goal(task="reach", values=np.array([1.3, 0.8, 0.55], dtype=np.float32))
        writer.write(conn, 1_000_000_000, store.serialize_cdr(msg, "pqm_msgs/msg/Goal"))
    print(json.dumps({"forged": str(path)}))


if __name__ == "__main__":
    {"read": read, "forge": forge}[sys.argv[1]](sys.argv[2])
