"""PyTorch CPU reference of one bit-flip optimisation step (PQM or DQN+HER).

The same work as `pqm bench train-step --env bitflip`: HER "future" sampling
(replay_k = 4) from a buffer of random-action episodes, input normalisation
with clipping, the losses of pqm_core (metric eq. 3 + aimer with a frozen
metric for PQM; clipped DQN target with 0 at the goal for DQN), backward,
Adam (lr 1e-3), polyak 0.95 after every step. Prints `steps_per_s=<n>` last.
"""
import argparse
import time

import numpy as np
import torch

from torch_common import mlp, polyak


class Buffer:
    def __init__(self, rng, episodes, n, task):
        T = len(task)
        self.T, self.n, self.task = T, n, np.array(task)
        s = rng.integers(0, 2, size=(episodes, n)).astype(np.float32)
        self.states = np.empty((episodes, T + 1, n), np.float32)
        self.actions = rng.integers(0, n, size=(episodes, T))
        self.states[:, 0] = s
        for t in range(T):
            s = s.copy()
            idx = self.actions[:, t]
            s[np.arange(episodes), idx] = 1.0 - s[np.arange(episodes), idx]
            self.states[:, t + 1] = s
        self.goals = rng.integers(0, 2, size=(episodes, T)).astype(np.float32)
        self.future_p = 0.8
        flat = self.states.reshape(-1, n)
        self.mean = flat.mean(0)
        self.std = np.maximum(flat.std(0), 0.01)
        ach = flat[:, self.task]
        self.gmean = ach.mean(0)
        self.gstd = np.maximum(ach.std(0), 0.01)

    def norm(self, x):
        return np.clip((np.clip(x, -200, 200) - self.mean) / self.std, -5, 5)

    def gnorm(self, g):
        return np.clip((np.clip(g, -200, 200) - self.gmean) / self.gstd, -5, 5)

    def draw(self, rng, b):
        e = rng.integers(0, len(self.states), b)
        t = rng.integers(0, self.T, b)
        fut = rng.random(b) < self.future_p
        tf = t + 1 + (rng.random(b) * (self.T - t)).astype(int)
        return e, t, fut, tf

    def metric_batch(self, rng, b):
        e, t, fut, tf = self.draw(rng, b)
        re = rng.integers(0, len(self.states), b)
        rt = rng.integers(0, self.T + 1, b)
        target = np.where(fut[:, None], self.states[e, tf], self.states[re, rt])
        nxt = self.states[e, t + 1]
        same = np.all(nxt == target, axis=1).astype(np.float32)
        return self.states[e, t], self.actions[e, t], nxt, target, same

    def goal_batch(self, rng, b):
        e, t, fut, tf = self.draw(rng, b)
        g = np.where(fut[:, None], self.states[e, tf][:, self.task], self.goals[e])
        return self.states[e, t], self.actions[e, t], self.states[e, t + 1], g


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=["pqm", "dqn"], default="pqm")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--bits", type=int, default=30)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--episodes", type=int, default=2000)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    n = a.bits
    task = list(range(n // 2))
    buf = Buffer(rng, a.episodes, n, task)
    B = 256
    task_t = torch.tensor(task)
    mean_t, std_t = torch.tensor(buf.mean), torch.tensor(buf.std)
    if a.algo == "pqm":
        metric = mlp([2 * n, 256, n])
        metric_t = mlp([2 * n, 256, n])
        metric_t.load_state_dict(metric.state_dict())
        aimer = mlp([n + len(task), 256, n])
        opt_m = torch.optim.Adam(metric.parameters(), lr=1e-3)
        opt_h = torch.optim.Adam(aimer.parameters(), lr=1e-3)
        for p_ in metric_t.parameters():
            p_.requires_grad_(False)

        def step():
            s, act, nxt, tgt, same = buf.metric_batch(rng, B)
            ns, nn_, nt = (torch.from_numpy(buf.norm(x).astype(np.float32)) for x in (s, nxt, tgt))
            act = torch.from_numpy(act).long()
            x = torch.cat([torch.cat([ns, nn_], 1), torch.cat([ns, nt], 1)], 0)
            with torch.no_grad():
                rem = metric_t(torch.cat([nn_, nt], 1)).min(1).values
            y = torch.cat([torch.ones(B), 1 + (1 - torch.from_numpy(same)) * rem])
            f = metric(x).gather(1, torch.cat([act, act])[:, None])[:, 0]
            loss = ((f - y) ** 2).mean() * 2
            opt_m.zero_grad(set_to_none=True)
            loss.backward()
            opt_m.step()
            s, _, _, g = buf.goal_batch(rng, B)
            ns = torch.from_numpy(buf.norm(s).astype(np.float32))
            ng = torch.from_numpy(buf.gnorm(g).astype(np.float32))
            h = torch.sigmoid(aimer(torch.cat([ns, ng], 1)))
            nh = ((h - mean_t) / std_t).clamp(-5, 5)
            metric.requires_grad_(False)
            fmin = metric(torch.cat([ns, nh], 1)).min(1).values
            metric.requires_grad_(True)
            d = (((h[:, task_t] - torch.from_numpy(g)) ** 2).sum(1) + 1e-8).sqrt()
            loss_h = fmin.mean() + 100.0 * d.mean()
            opt_h.zero_grad(set_to_none=True)
            loss_h.backward()
            opt_h.step()
            polyak(metric_t, metric)
    else:
        q = mlp([n + len(task), 256, n])
        q_t = mlp([n + len(task), 256, n])
        q_t.load_state_dict(q.state_dict())
        for p_ in q_t.parameters():
            p_.requires_grad_(False)
        opt = torch.optim.Adam(q.parameters(), lr=1e-3)
        gamma = 0.98
        clip = -1.0 / (1.0 - gamma)

        def step():
            s, act, nxt, g = buf.goal_batch(rng, B)
            ns, nn_ = (torch.from_numpy(buf.norm(x).astype(np.float32)) for x in (s, nxt))
            ng = torch.from_numpy(buf.gnorm(g).astype(np.float32))
            reached = torch.from_numpy(np.all(np.abs(nxt[:, task] - g) < 0.5, axis=1))
            with torch.no_grad():
                nq = q_t(torch.cat([nn_, ng], 1)).max(1).values
                y = torch.where(reached, torch.zeros(B), (-1 + gamma * nq).clamp(clip, 0))
            qa = q(torch.cat([ns, ng], 1)).gather(1, torch.from_numpy(act).long()[:, None])[:, 0]
            loss = ((qa - y) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            polyak(q_t, q)

    for _ in range(100):
        step()
    t0 = time.perf_counter()
    for _ in range(a.steps):
        step()
    secs = time.perf_counter() - t0
    print(f"bench=train-step impl=pytorch-{torch.__version__} env=bitflip bits={n} algo={a.algo} "
          f"threads={a.threads} batch={B} steps={a.steps} seconds={secs:.3f}")
    print(f"steps_per_s={a.steps / secs:.1f}")


if __name__ == "__main__":
    main()
