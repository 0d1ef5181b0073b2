"""Checks a generated URDF with an independent library (yourdfpy, with
trimesh for the meshes) against poses the simulation computed.

Input (a JSON file, argv[1]):
  {"urdf": PATH, "root": "base_link",
   "configs": [{"joints": {name: position}, "links": {name: [x, y, z, qw, qx, qy, qz]}}],
   "mesh_bounds": [[link, [lo x, y, z], [hi x, y, z]], ...]}
where each config's link poses are MuJoCo's, relative to the root link.

Prints one JSON line: the URDF's actuated joint names, its links, the
largest position (m) and rotation (rad) error of forward kinematics over
every config and link, and, for each mesh visual, the largest difference
(m) between the bounds of the mesh file's vertices placed by the URDF and
those MuJoCo simulates.

Usage: urdf_check.py INPUT.json
"""

import json
import sys
from urllib.parse import urlparse

import numpy as np
import trimesh
import yourdfpy


def quat_matrix(wxyz):
    w, x, y, z = wxyz
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_angle(a, b):
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def mesh_file(uri):
    parsed = urlparse(uri)
    return parsed.path if parsed.scheme == "file" else uri


def main():
    spec = json.load(open(sys.argv[1]))
    robot = yourdfpy.URDF.load(spec["urdf"], load_meshes=False, build_scene_graph=True,
                               build_collision_scene_graph=False)
    root = spec["root"]
    worst_pos, worst_rot, worst_at = 0.0, 0.0, None
    for config in spec["configs"]:
        robot.update_cfg(config["joints"])
        for link, pose in config["links"].items():
            t = robot.get_transform(frame_to=link, frame_from=root)
            pos = float(np.linalg.norm(t[:3, 3] - np.array(pose[:3])))
            rot = rotation_angle(t[:3, :3], quat_matrix(pose[3:]))
            if pos > worst_pos or rot > worst_rot:
                worst_at = link
            worst_pos, worst_rot = max(worst_pos, pos), max(worst_rot, rot)
    # Each mesh visual: its file's vertices, scaled and placed by the URDF.
    placed = {}
    for link in robot.robot.links:
        for v in link.visuals:
            if v.geometry.mesh is None:
                continue
            m = v.geometry.mesh
            mesh = trimesh.load(mesh_file(m.filename), force="mesh")
            scale = np.array(m.scale if m.scale is not None else [1.0, 1.0, 1.0])
            verts = mesh.vertices * scale
            origin = v.origin if v.origin is not None else np.eye(4)
            verts = verts @ origin[:3, :3].T + origin[:3, 3]
            placed.setdefault(link.name, []).append((verts.min(axis=0), verts.max(axis=0)))
    mesh_errors = []
    for link, lo, hi in spec["mesh_bounds"]:
        options = placed.get(link, [])
        errs = [float(max(np.abs(a - np.array(lo)).max(), np.abs(b - np.array(hi)).max())) for a, b in options]
        mesh_errors.append([link, min(errs) if errs else None])
    print(json.dumps({
        "actuated_joints": list(robot.actuated_joint_names),
        "links": [link.name for link in robot.robot.links],
        "max_position_error_m": worst_pos,
        "max_rotation_error_rad": worst_rot,
        "worst_link": worst_at,
        "mesh_bound_errors_m": mesh_errors,
    }))


if __name__ == "__main__":
    main()
