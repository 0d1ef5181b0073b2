"""Python side of the Fetch simulation benchmark: gymnasium-robotics'
env.step (random actions, a reset every 50 steps, one thread), wrapped as
gym.make returns it and unwrapped. Prints `steps_per_s=<n>` (the wrapped env)
last. The physics-only limit is measured on the Rust side, inside the same
trajectory (a bare mj_step loop without the env's mocap handling would
simulate other, harder dynamics)."""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "python"))
from fetch_reference import ENVS, install_shim  # noqa: E402


def run(env, actions, reset_every=50):
    env.reset(seed=1)
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        if i % reset_every == 0:
            env.reset()
        env.step(a)
    return time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="fetch-push")
    p.add_argument("--steps", type=int, default=5000)
    a = p.parse_args()
    install_shim()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(ENVS[a.env])
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(a.steps, 4))
    run(env, actions[:200])
    wrapped = a.steps / run(env, actions)
    unwrapped = a.steps / run(env.unwrapped, actions)
    print(f"bench=sim impl=python-gymnasium-robotics env={a.env} threads=1 steps={a.steps} "
          f"gym_make_env_steps_per_s={wrapped:.1f} unwrapped_env_steps_per_s={unwrapped:.1f}")
    print(f"steps_per_s={wrapped:.1f}")


if __name__ == "__main__":
    main()
