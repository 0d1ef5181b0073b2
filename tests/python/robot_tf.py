"""The robot on the wire against its own description, as a ROS 2 user's
tools would combine them: /robot_description parsed by an independent URDF
library (yourdfpy), forward kinematics of that URDF from /joint_states
compared with the link frames on /tf of the same stamp, and every joint of
the URDF on /tf (moving) or /tf_static (fixed). Used by
ros2_conformance.py."""

import os
import tempfile

import numpy as np
import yourdfpy

# Position and rotation tolerances of a link frame against the URDF's.
POSITION_M = 1e-3
ROTATION_RAD = 1e-3


def quat_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def frames(transforms):
    """{(parent, child): 4x4 matrix} of TransformStamped samples."""
    out = {}
    for t in transforms:
        m = np.eye(4)
        r, p = t.transform.rotation, t.transform.translation
        m[:3, :3] = quat_matrix(r.x, r.y, r.z, r.w)
        m[:3, 3] = [p.x, p.y, p.z]
        out[(t.header.frame_id, t.child_frame_id)] = m
    return out


def load(urdf_text):
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as f:
        f.write(urdf_text)
    try:
        return yourdfpy.URDF.load(f.name, load_meshes=False, build_collision_scene_graph=False)
    finally:
        os.unlink(f.name)


def check(urdf_text, static, tf_by_stamp, joints_by_stamp, failed, seen):
    """`static`: the /tf_static transforms; `tf_by_stamp` and
    `joints_by_stamp`: {stamp ns: transforms} and {stamp ns: {joint: q}}."""
    if not urdf_text:
        failed.append("/robot_description: nothing received (transient-local, so a late joiner gets it)")
        return
    robot = load(urdf_text)
    joints = robot.robot.joints
    moving = {(j.parent, j.child) for j in joints if j.type != "fixed"}
    fixed = {(j.parent, j.child) for j in joints if j.type == "fixed"}
    static_pairs = set(frames(static))
    tf_pairs = set().union(*(set(frames(t)) for t in tf_by_stamp.values())) if tf_by_stamp else set()
    seen["robot_description"] = {"links": len(robot.robot.links), "moving_joints": len(moving),
                                 "fixed_joints": len(fixed)}
    if not fixed <= static_pairs:
        failed.append(f"/tf_static lacks the URDF's fixed joints {sorted(fixed - static_pairs)[:5]}")
    if not moving <= tf_pairs:
        failed.append(f"/tf lacks the URDF's moving joints {sorted(moving - tf_pairs)[:5]}")
    names = set(robot.actuated_joint_names)
    published = set().union(*(set(j) for j in joints_by_stamp.values())) if joints_by_stamp else set()
    if names != published:
        failed.append(f"URDF joints {sorted(names)} vs /joint_states {sorted(published)}")
    # Forward kinematics of the URDF at each joint state vs /tf at its stamp.
    stamps = sorted(set(tf_by_stamp) & set(joints_by_stamp))
    worst = [0.0, 0.0]
    for stamp in stamps[:: max(1, len(stamps) // 60)]:
        robot.update_cfg({n: q for n, q in joints_by_stamp[stamp].items() if n in names})
        for (parent, child), m in frames(tf_by_stamp[stamp]).items():
            if (parent, child) not in moving:
                continue
            want = robot.get_transform(frame_to=child, frame_from=parent)
            worst[0] = max(worst[0], float(np.linalg.norm(want[:3, 3] - m[:3, 3])))
            c = (np.trace(want[:3, :3].T @ m[:3, :3]) - 1.0) / 2.0
            worst[1] = max(worst[1], float(np.arccos(np.clip(c, -1.0, 1.0))))
    seen["robot_tf"] = {"stamps_compared": len(stamps[:: max(1, len(stamps) // 60)]),
                        "max_position_error_m": worst[0], "max_rotation_error_rad": worst[1]}
    if len(stamps) < 10:
        failed.append(f"/joint_states and /tf share too few stamps: {len(stamps)}")
    if worst[0] > POSITION_M or worst[1] > ROTATION_RAD:
        failed.append(f"/tf vs the URDF's kinematics from /joint_states: {seen['robot_tf']}")
