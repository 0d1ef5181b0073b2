"""Stable-Baselines3's DDPG+HER on gymnasium-robotics' FetchPush-v4: the
Python anchor of the time-to-0.9 comparison (docs/BENCHMARKS.md, issue 30
item 4). Run by `scripts/bench.sh time-to-09`, never by the test command;
needs its own venv (.venv-sb3: stable-baselines3, PyTorch CPU,
gymnasium-robotics, mujoco).

The settings follow `checkpoints/fetch-push-ddpg` (the HER baselines'
recipe) wherever SB3 exposes them, so that the same env steps buy the same
optimisation steps:

- one environment, 8 episodes (400 env steps) then 40 gradient steps of a
  256 batch (`train_freq=(8, "episode")`, `gradient_steps=40`): 0.1
  updates per env step, as pqm's 50 cycles x (8 episodes, 40 steps) epoch;
- HER `future` relabelling with 4 sampled goals (pqm's replay_k 4), buffer
  10^6, actor and critic 3 x 256, Adam 1e-3, tau 0.05 (pqm's polyak 0.95),
  gamma 0.98 (1 - 1/T), Gaussian action noise 0.2;
- observations and goals normalised with running statistics clipped at 5
  (`VecNormalize`; the buffer keeps raw values and relabelled goals are
  normalised at sampling, as pqm does).

What SB3's DDPG has no switch for, and pqm's recipe has: the 30 % random
actions, the actor's action-squared penalty and the target clipped to
[-1/(1-gamma), 0]. Those stay off here (SB3 as a user gets it).

Every 20 000 env steps (one pqm epoch) it runs 10 greedy test episodes of
50 steps on a second env with the training statistics frozen, success at
the last step (pqm's and the HER baselines' definition), and appends a row
to `OUT/curve.csv` in pqm's curve format (`pqm compare --x wall` draws it
beside pqm's runs; the wall time includes collection, training and the
test episodes, as pqm's does).
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "python"))
from fetch_reference import install_shim  # noqa: E402

HEADER = "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,actor_loss,wall_s"
EPISODE_LEN = 50


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=1, help="seed of the env, the networks and the noise")
    p.add_argument("--epochs", type=int, default=100, help="epochs of 20 000 env steps to run at most")
    p.add_argument("--stop-at", type=float, default=None,
                   help="stop after the first epoch whose test success is at least this (default: run all epochs)")
    p.add_argument("--threads", type=int, default=1, help="PyTorch compute threads")
    p.add_argument("--out", required=True, help="run folder: curve.csv is written there, one row an epoch")
    return p.parse_args()


def make_env(seed):
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def test_episodes(model, train_env, test_env, episodes):
    """Greedy episodes with the training statistics frozen: success at the
    last step and the first step the goal held, per episode."""
    test_env.obs_rms = train_env.obs_rms
    successes, first = [], []
    for _ in range(episodes):
        obs = test_env.reset()
        reached = EPISODE_LEN
        for t in range(EPISODE_LEN):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, done, info = test_env.step(action)
            ok = bool(info[0]["is_success"])
            if ok and reached == EPISODE_LEN:
                reached = t + 1
            if done[0]:
                break
        successes.append(ok)
        first.append(reached)
    return float(np.mean(successes)), float(np.median(first))


def main():
    a = parse_args()
    import torch

    torch.set_num_threads(a.threads)
    install_shim()
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    train_env = VecNormalize(DummyVecEnv([lambda: make_env(a.seed)]), norm_reward=False, clip_obs=5.0, gamma=0.98)
    test_env = VecNormalize(DummyVecEnv([lambda: make_env(a.seed + 1000)]), training=False, norm_reward=False,
                            clip_obs=5.0, gamma=0.98)
    model = DDPG(
        "MultiInputPolicy",
        train_env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=400,
        batch_size=256,
        tau=0.05,
        gamma=0.98,
        train_freq=(8, "episode"),
        gradient_steps=40,
        action_noise=NormalActionNoise(np.zeros(4), 0.2 * np.ones(4)),
        policy_kwargs=dict(net_arch=[256, 256, 256]),
        seed=a.seed,
        verbose=0,
    )
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "curve.csv")
    with open(path, "w") as f:
        f.write(HEADER + "\n")
    start = time.perf_counter()
    for epoch in range(1, a.epochs + 1):
        model.learn(total_timesteps=20_000, reset_num_timesteps=False)
        rate, median = test_episodes(model, train_env, test_env, 10)
        logged = model.logger.name_to_value
        row = [epoch, model.num_timesteps, model._n_updates, f"{rate:.4f}", f"{median:.2f}",
               f"{logged.get('train/critic_loss', float('nan')):.6f}", "0.000000",
               f"{logged.get('train/actor_loss', float('nan')):.6f}", f"{time.perf_counter() - start:.3f}"]
        with open(path, "a") as f:
            f.write(",".join(str(x) for x in row) + "\n")
        print(f"epoch {epoch} env_steps {model.num_timesteps} success {rate:.2f} wall_s {row[-1]}", flush=True)
        if a.stop_at is not None and rate >= a.stop_at:
            break


if __name__ == "__main__":
    main()
