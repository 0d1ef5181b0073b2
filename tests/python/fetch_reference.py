"""Reference trajectories of gymnasium-robotics' Fetch v4 envs, for the Rust
parity test (tests/fetch_parity.rs) and for `pqm replay` checks.

gymnasium-robotics 1.4.2 compares MuJoCo 3.17's enum objects with numpy
integers (`joint_type in (mjJNT_HINGE, mjJNT_SLIDE)`, `eq_type ==
mjEQ_WELD`), which fails: `gym.make` raises, and the weld checks silently
never match. The shim below hands `mujoco_utils` a view of the `mujoco`
module whose `mjtJoint` and `mjtEq` are plain integers with the same values.
It changes no physics call: every MuJoCo function is the real one.

Usage: fetch_reference.py OUT_DIR [--steps 200] [--seeds 0,1,2] [--dtypes float64,float32]
Writes OUT_DIR/<env>-seed<k>.json (float64 actions) and
OUT_DIR/<env>-seed<k>-float32.json (the same script's actions as a float32
array, as a PyTorch policy hands them to `env.step`: gymnasium then clips
and scales them in float32) with the state after reset, the actions and
every step's outputs.
"""
import argparse
import json
import os
import types

import mujoco
import numpy as np


def install_shim():
    from gymnasium_robotics.utils import mujoco_utils

    def plain(enum_type):
        return types.SimpleNamespace(
            **{name: int(getattr(enum_type, name)) for name in dir(enum_type) if name.startswith("mj")}
        )

    view = types.SimpleNamespace(**{k: getattr(mujoco, k) for k in dir(mujoco) if not k.startswith("__")})
    view.mjtJoint = plain(mujoco.mjtJoint)
    view.mjtEq = plain(mujoco.mjtEq)
    mujoco_utils.mujoco = view


ENVS = {
    "fetch-reach": "FetchReach-v4",
    "fetch-push": "FetchPush-v4",
    "fetch-slide": "FetchSlide-v4",
    "fetch-pick-and-place": "FetchPickAndPlace-v4",
}


def scripted_actions(env, rng, steps, dtype):
    """Drive the gripper to the object, press on it / close the gripper on
    it, then towards the goal, with noise: trajectories that make contact."""
    u = env.unwrapped
    obs = u._get_obs()
    actions = []
    outputs = []
    for t in range(steps):
        o = obs["observation"]
        grip = o[:3]
        if u.has_object:
            obj = o[3:6]
            phase = (t // 25) % 4
            if phase == 0:
                target, g = obj + np.array([0.0, 0.0, 0.06]), 1.0
            elif phase == 1:
                target, g = obj + np.array([0.0, 0.0, 0.0]), 1.0
            elif phase == 2:
                target, g = obj, -1.0
            else:
                target, g = u.goal + np.array([0.0, 0.0, 0.02]), -1.0
        else:
            target, g = u.goal, 0.0
        a = np.clip(10.0 * (target - grip), -1.0, 1.0) + rng.normal(0.0, 0.3, size=3)
        action = np.concatenate([a, [g + rng.normal(0.0, 0.2)]]).astype(np.float64)
        if t % 37 == 5:
            action[0] = 1.7  # out of range: exercises the clipping
        action = action.astype(dtype)
        obs, reward, _, _, info = u.step(action)
        u.reward_type = "dense"
        dense = u.compute_reward(obs["achieved_goal"], u.goal, info)
        u.reward_type = "sparse"
        actions.append([float(x) for x in action])
        outputs.append(
            {
                "observation": obs["observation"].tolist(),
                "achieved_goal": obs["achieved_goal"].tolist(),
                "desired_goal": obs["desired_goal"].tolist(),
                "reward": float(reward),
                "dense_reward": float(dense),
                "is_success": bool(info["is_success"]),
                "qpos": u.data.qpos.tolist(),
            }
        )
    return actions, outputs


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--dtypes", default="float64,float32")
    args = p.parse_args()
    install_shim()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    os.makedirs(args.out, exist_ok=True)
    runs = [
        (name, gym_id, seed, dtype)
        for name, gym_id in ENVS.items()
        for seed in [int(s) for s in args.seeds.split(",")]
        for dtype in args.dtypes.split(",")
    ]
    for name, gym_id, seed, dtype in runs:
        env = gym.make(gym_id)
        obs, _ = env.reset(seed=seed)
        u = env.unwrapped
        state = {
            "qpos": u.data.qpos.tolist(),
            "qvel": u.data.qvel.tolist(),
            "time": float(u.data.time),
            "goal": u.goal.tolist(),
        }
        reset = {
            "observation": obs["observation"].tolist(),
            "achieved_goal": obs["achieved_goal"].tolist(),
            "desired_goal": obs["desired_goal"].tolist(),
        }
        rng = np.random.default_rng(1000 + seed)
        actions, steps = scripted_actions(env, rng, args.steps, np.dtype(dtype))
        suffix = "" if dtype == "float64" else f"-{dtype}"
        with open(os.path.join(args.out, f"{name}-seed{seed}{suffix}.json"), "w") as f:
            json.dump({"env": name, "seed": seed, "dtype": dtype, "state": state, "reset": reset, "actions": actions, "steps": steps}, f)
        env.close()


if __name__ == "__main__":
    main()
