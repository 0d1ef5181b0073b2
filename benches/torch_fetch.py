"""PyTorch CPU reference of one continuous optimisation step on Fetch.

The same work as `pqm bench train-step --env fetch-push --algo pqm|ddpg`:
HER "future" sampling (replay_k = 4) from a buffer of 200 random episodes
(T = 50, 25-d states, achieved goal = coordinates 3..6), input
normalisation with clipping, then

- pqm (the paper's sizes: critic 54 -> 512 x3 -> 1 with softplus, actor
  50 -> 512 x3 -> 4 with tanh, aimer 28 -> 256 x3 -> 25): the critic loss of
  pqm_core (both Bellman terms on 2 x 256 rows, plus the term on the
  frozen aimer's targets), the actor through the frozen critic with the
  squared pre-activation penalty, the aimer through the frozen actor and
  critic with lambda1 * distance + lambda2 * validity;
- ddpg (the HER baselines' sizes, 3 x 256): clipped target with
  gamma = 1 - 1/T and 0 when the goal is reached, actor through the frozen
  critic with the action penalty;

each with Adam (lr 1e-3) and polyak 0.95 of the target networks after every
step. Frozen networks compute no weight gradients (requires_grad off), as
in candle. Prints `steps_per_s=<n>` last.
"""
import argparse
import time

import numpy as np
import torch
from torch.nn.functional import softplus

from torch_common import mlp, polyak

T, D, DA = 50, 25, 4
GOAL = [3, 4, 5]


class Buffer:
    def __init__(self, rng, episodes):
        steps = rng.normal(0, 0.02, size=(episodes, T + 1, D)).astype(np.float32)
        self.states = np.cumsum(steps, axis=1) + rng.normal(1.0, 0.1, size=(episodes, 1, D)).astype(np.float32)
        self.actions = rng.uniform(-1, 1, size=(episodes, T, DA)).astype(np.float32)
        self.goals = self.states[:, -1, GOAL] + rng.normal(0, 0.1, size=(episodes, 3)).astype(np.float32)
        flat = self.states.reshape(-1, D)
        self.mean, self.std = flat.mean(0), np.maximum(flat.std(0), 0.01)
        ach = flat[:, GOAL]
        self.gmean, self.gstd = ach.mean(0), np.maximum(ach.std(0), 0.01)
        self.future_p = 1 - 1 / (1 + 4)

    def norm(self, x):
        return torch.from_numpy(np.clip((np.clip(x, -200, 200) - self.mean) / self.std, -5, 5).astype(np.float32))

    def gnorm(self, g):
        return torch.from_numpy(np.clip((np.clip(g, -200, 200) - self.gmean) / self.gstd, -5, 5).astype(np.float32))

    def draw(self, rng, b):
        e = rng.integers(0, len(self.states), b)
        t = rng.integers(0, T, b)
        fut = rng.random(b) < self.future_p
        tf = t + 1 + (rng.random(b) * (T - t)).astype(int)
        return e, t, fut, tf

    def metric_batch(self, rng, b):
        e, t, fut, tf = self.draw(rng, b)
        re, rt = rng.integers(0, len(self.states), b), rng.integers(0, T + 1, b)
        target = np.where(fut[:, None], self.states[e, tf], self.states[re, rt])
        nxt = self.states[e, t + 1]
        same = np.all(nxt == target, axis=1).astype(np.float32)
        return self.states[e, t], self.actions[e, t], nxt, target, same

    def goal_batch(self, rng, b):
        e, t, fut, tf = self.draw(rng, b)
        g = np.where(fut[:, None], self.states[e, tf][:, GOAL], self.goals[e])
        return self.states[e, t], self.actions[e, t], self.states[e, t + 1], g


def frozen(*nets):
    for n in nets:
        n.requires_grad_(False)


def thawed(*nets):
    for n in nets:
        n.requires_grad_(True)


def copy_of(net, sizes):
    c = mlp(sizes)
    c.load_state_dict(net.state_dict())
    frozen(c)
    return c


def pqm(buf, rng, B):
    cs, as_, hs = [2 * D + DA, 512, 512, 512, 1], [2 * D, 512, 512, 512, DA], [D + 3, 256, 256, 256, D]
    critic, actor, aimer = mlp(cs), mlp(as_), mlp(hs)
    critic_t, actor_t = copy_of(critic, cs), copy_of(actor, as_)
    opt_c, opt_a, opt_h = (torch.optim.Adam(n.parameters(), lr=1e-3) for n in (critic, actor, aimer))
    mean, std = torch.from_numpy(buf.mean), torch.from_numpy(buf.std)
    idx = torch.tensor(GOAL)

    def f(net, s, t, a):
        return softplus(net(torch.cat([s, t, a], 1)))[:, 0]

    def step():
        s, a, n, t, same = buf.metric_batch(rng, B)
        S, N, Tt, A = buf.norm(s), buf.norm(n), buf.norm(t), torch.from_numpy(a)
        with torch.no_grad():
            rest = f(critic_t, N, Tt, torch.tanh(actor_t(torch.cat([N, Tt], 1))))
        y = torch.cat([torch.ones(B), 1 + (1 - torch.from_numpy(same)) * rest])
        fv = f(critic, torch.cat([S, S]), torch.cat([N, Tt]), torch.cat([A, A]))
        loss = ((fv - y) ** 2).mean() * 2
        s2, a2, n2, g2 = buf.goal_batch(rng, B)
        S2, N2, G2, A2 = buf.norm(s2), buf.norm(n2), buf.gnorm(g2), torch.from_numpy(a2)
        with torch.no_grad():
            h = aimer(torch.cat([S2, G2], 1))
            y2 = f(critic_t, N2, h, torch.tanh(actor_t(torch.cat([N2, h], 1)))) + 1
        loss = loss + ((f(critic, S2, h, A2) - y2) ** 2).mean()
        opt_c.zero_grad(set_to_none=True)
        loss.backward()
        opt_c.step()
        frozen(critic)
        pre = actor(torch.cat([S, Tt], 1))
        aloss = f(critic, S, Tt, torch.tanh(pre)).mean() + (pre ** 2).mean()
        opt_a.zero_grad(set_to_none=True)
        aloss.backward()
        opt_a.step()
        frozen(actor)
        s3, _, _, g3 = buf.goal_batch(rng, B)
        S3, G3 = buf.norm(s3), buf.gnorm(g3)
        h = aimer(torch.cat([S3, G3], 1))
        fh = f(critic, S3, h, torch.tanh(actor(torch.cat([S3, h], 1))))
        raw = h * std + mean
        dist = (((raw[:, idx] - torch.from_numpy(g3)) ** 2).sum(1) + 1e-8).sqrt()
        rng_pen = (torch.relu(h.abs() - 3) ** 2).sum(1)
        incons = (((raw[:, 6:9] - (raw[:, 3:6] - raw[:, 0:3])) * 100) ** 2).sum(1)
        hloss = fh.mean() + 500 * dist.mean() + 50 * (rng_pen + incons).mean()
        opt_h.zero_grad(set_to_none=True)
        hloss.backward()
        opt_h.step()
        thawed(critic, actor)
        polyak(critic_t, critic)
        polyak(actor_t, actor)

    return step


def ddpg(buf, rng, B):
    cs, as_ = [D + 3 + DA, 256, 256, 256, 1], [D + 3, 256, 256, 256, DA]
    critic, actor = mlp(cs), mlp(as_)
    critic_t, actor_t = copy_of(critic, cs), copy_of(actor, as_)
    opt_c, opt_a = (torch.optim.Adam(n.parameters(), lr=1e-3) for n in (critic, actor))
    gamma = 1 - 1 / T
    clip = -1 / (1 - gamma)

    def step():
        s, a, n, g = buf.goal_batch(rng, B)
        reached = torch.from_numpy(np.linalg.norm(n[:, GOAL] - g, axis=1) < 0.05)
        G = buf.gnorm(g)
        X, XN, A = torch.cat([buf.norm(s), G], 1), torch.cat([buf.norm(n), G], 1), torch.from_numpy(a)
        with torch.no_grad():
            qn = critic_t(torch.cat([XN, torch.tanh(actor_t(XN))], 1))[:, 0]
            y = torch.clamp(-1 + gamma * qn, clip, 0.0)
            y = torch.where(reached, torch.zeros_like(y), y)
        q = critic(torch.cat([X, A], 1))[:, 0]
        loss = ((q - y) ** 2).mean()
        opt_c.zero_grad(set_to_none=True)
        loss.backward()
        opt_c.step()
        frozen(critic)
        pi = torch.tanh(actor(X))
        aloss = -critic(torch.cat([X, pi], 1)).mean() + (pi ** 2).mean()
        opt_a.zero_grad(set_to_none=True)
        aloss.backward()
        opt_a.step()
        thawed(critic)
        polyak(critic_t, critic)
        polyak(actor_t, actor)

    return step


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=["pqm", "ddpg"], default="pqm")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--episodes", type=int, default=200)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    buf = Buffer(rng, a.episodes)
    step = (pqm if a.algo == "pqm" else ddpg)(buf, rng, 256)
    for _ in range(20):
        step()
    start = time.perf_counter()
    for _ in range(a.steps):
        step()
    secs = time.perf_counter() - start
    print(f"bench=train-step impl=pytorch env=fetch-push algo={a.algo} threads={a.threads} batch=256 steps={a.steps} seconds={secs:.3f} torch={torch.__version__}")
    print(f"steps_per_s={a.steps / secs:.1f}")


if __name__ == "__main__":
    main()
