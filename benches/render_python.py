"""Python side of `pqm bench render`: MuJoCo's own Python renderer
(`mujoco.Renderer`, EGL) on the same Fetch scene, camera and frame size as
the Rust renderer, drawing a moving arm: per frame the joint positions move
a little, `mj_forward`, `update_scene`, `render` (which reads the pixels
back). The Rust side passes the camera so both draw the same view. Prints
`render_fps=<n>` last.
"""
import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--model", required=True, help="the Fetch MJCF file")
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--lookat", default="1.25,0.75,0.55")
    p.add_argument("--distance", type=float, default=1.6)
    p.add_argument("--azimuth", type=float, default=150.0)
    p.add_argument("--elevation", type=float, default=-24.0)
    a = p.parse_args()
    model = mujoco.MjModel.from_xml_path(a.model)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, a.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, a.height)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, a.height, a.width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [float(x) for x in a.lookat.split(",")]
    cam.distance, cam.azimuth, cam.elevation = a.distance, a.azimuth, a.elevation
    rng = np.random.default_rng(0)
    qpos0 = data.qpos.copy()
    frames = []

    def frame():
        data.qpos[:] = qpos0 + rng.normal(0.0, 0.01, size=qpos0.shape)
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, cam)
        return renderer.render()

    for _ in range(5):  # warm-up
        frame()
    t0 = time.perf_counter()
    for _ in range(a.frames):
        frames.append(frame().std())
    elapsed = time.perf_counter() - t0
    assert min(frames) > 1.0, "blank frames"
    print(f"python mujoco.Renderer {a.width}x{a.height}: {a.frames} frames in {elapsed:.2f} s")
    print(f"render_fps={a.frames / elapsed:.2f}")
    renderer.close()


if __name__ == "__main__":
    main()
