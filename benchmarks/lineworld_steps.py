"""Per-step cost of the lineworld reproduction's three methods: ours against plain PyTorch.

``prdc-reproduce lineworld`` trains BEAR, TD3+BC and PRDC for 10k steps on each of
four datasets over 5 seeds: 20 jobs of each method, on 2 workers. This script
measures what one gradient step of each costs, and what the 60 jobs' steps would
take on 2 workers at that cost (setup, evaluation and plots not included), for:

- ours: the reproduction's own configs (``prdc_torchrl.reproduce.LINEWORLD_OVERRIDES``
  on lineworld-hard: (64, 64) networks, BEAR's VAE (64, 64) too), built by
  ``prdc_torchrl.train.build_trainer``; one step is ``rb.sample(256)`` +
  ``stepper.step(trainer, batch)``, what the trainer runs per step minus its hooks.
  BEAR is timed past its warm start (the full objective), as in 9 of its 10k steps.
- plain: the same updates written here in plain PyTorch at the same sizes
  (``nn.Sequential`` networks, fused Adam, states normalised once in the buffer, as
  the official codes do): TD3+BC and PRDC as in the official PRDC code (twin
  critics, target-policy smoothing, an actor step every 2nd call, PRDC's neighbour
  from ``scipy.spatial.cKDTree.query`` on ``(beta z(s), pi(s))``); BEAR-QL as in
  :class:`prdc_torchrl.baselines.BEARLoss` (VAE step, ensemble critic step against
  10 target-actor samples, actor step on the Lagrangian with 5 samples and the
  Laplacian MMD, dual step, soft updates). It is a yardstick for the cost of the
  computation without TorchRL's modules, not a product, and its numbers are not
  checked against ours.

Blocks of steps of each arm are interleaved (order rotating), repeated; the table
reports medians. ``torch.set_num_threads(1)``, as each reproduction worker runs.

Run: ``python benchmarks/lineworld_steps.py [--quick]``.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree
from torch import nn

from _common import BATCH, machine_line, median, print_table

from prdc_torchrl.reproduce import LINEWORLD_OVERRIDES  # noqa: E402  (after _common: sys.path)
from prdc_torchrl.train import build_trainer, compose_config  # noqa: E402

TASK = "lineworld-hard"
JOBS_PER_METHOD = 20  # 4 datasets x 5 seeds
STEPS_PER_JOB = 10_000
WORKERS = 2


def mlp(n_in: int, n_out: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers, width = [], n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, n_out))


class PlainData:
    """The dataset as tensors, states normalised once; uniform sampling with replacement."""

    def __init__(self, data):
        obs = data["observation"]
        self.mean, self.std = obs.mean(0), obs.std(0).clamp_min(1e-3)
        self.s = (obs - self.mean) / self.std
        self.a = data["action"]
        self.r = data["next", "reward"]
        self.s2 = (data["next", "observation"] - self.mean) / self.std
        self.nd = 1.0 - data["next", "terminated"].float()

    def sample(self):
        i = torch.randint(0, self.s.shape[0], (BATCH,))
        return self.s[i], self.a[i], self.r[i], self.s2[i], self.nd[i]


class PlainTD3BC:
    """TD3+BC (``beta=None``) or PRDC (the neighbour from a cKDTree) in plain PyTorch."""

    def __init__(self, data: PlainData, hidden, *, alpha=2.5, beta=None):
        s_dim, a_dim = data.s.shape[-1], data.a.shape[-1]
        self.data, self.alpha, self.beta = data, alpha, beta
        self.actor = nn.Sequential(mlp(s_dim, a_dim, hidden), nn.Tanh())
        self.q1, self.q2 = mlp(s_dim + a_dim, 1, hidden), mlp(s_dim + a_dim, 1, hidden)
        self.actor_t, self.q1_t, self.q2_t = (copy.deepcopy(m) for m in (self.actor, self.q1, self.q2))
        self.opt_a = torch.optim.Adam(self.actor.parameters(), 3e-4, fused=True)
        self.opt_q = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], 3e-4, fused=True)
        self.it = 0
        if beta is not None:
            self.tree = cKDTree(torch.cat([beta * data.s, data.a], -1).double().numpy())

    def step(self):
        self.it += 1
        s, a, r, s2, nd = self.data.sample()
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            a2 = (self.actor_t(s2) + noise).clamp(-1, 1)
            x2 = torch.cat([s2, a2], -1)
            y = r + 0.99 * nd * torch.min(self.q1_t(x2), self.q2_t(x2))
        x = torch.cat([s, a], -1)
        loss_q = F.mse_loss(self.q1(x), y) + F.mse_loss(self.q2(x), y)
        self.opt_q.zero_grad(set_to_none=True)
        loss_q.backward()
        self.opt_q.step()
        if self.it % 2:
            return
        pi = self.actor(s)
        target = a
        if self.beta is not None:
            key = torch.cat([self.beta * s, pi.detach()], -1).double().numpy()
            _, idx = self.tree.query(key, k=1)
            target = self.data.a[torch.from_numpy(np.asarray(idx))]
        q = self.q1(torch.cat([s, pi], -1))
        lmbda = self.alpha / q.abs().mean().detach()
        loss_a = -lmbda * q.mean() + F.mse_loss(pi, target)
        self.opt_a.zero_grad(set_to_none=True)
        loss_a.backward()
        self.opt_a.step()
        soft_update((self.actor, self.actor_t), (self.q1, self.q1_t), (self.q2, self.q2_t))


class PlainBEAR:
    """BEAR-QL's update (past its warm start) in plain PyTorch."""

    def __init__(self, data: PlainData, hidden, vae_hidden):
        s_dim, a_dim = data.s.shape[-1], data.a.shape[-1]
        self.data, self.latent = data, 2 * a_dim
        self.actor = mlp(s_dim, 2 * a_dim, hidden)  # loc and pre-softplus scale
        self.qs = [mlp(s_dim + a_dim, 1, hidden) for _ in range(2)]
        self.actor_t, self.qs_t = copy.deepcopy(self.actor), copy.deepcopy(self.qs)
        self.enc = mlp(s_dim + a_dim, 2 * self.latent, vae_hidden)
        self.dec = mlp(s_dim + self.latent, a_dim, vae_hidden)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), 1e-4, fused=True)
        self.opt_q = torch.optim.Adam([p for q in self.qs for p in q.parameters()], 3e-4, fused=True)
        self.opt_v = torch.optim.Adam([*self.enc.parameters(), *self.dec.parameters()], 3e-4,
                                      fused=True)
        self.opt_l = torch.optim.Adam([self.log_alpha], 1e-3)

    @staticmethod
    def policy_samples(net, s, n):
        loc, scale = net(s).chunk(2, -1)
        pre_tanh = loc + F.softplus(scale) * torch.randn(n, *loc.shape)
        return pre_tanh, torch.tanh(pre_tanh)

    @staticmethod
    def mmd(x, y, sigma=20.0):
        def mean_kernel(u, v):
            return torch.exp(-(u.unsqueeze(1) - v.unsqueeze(0)).abs().sum(-1) / (2 * sigma)).mean((0, 1))

        return (mean_kernel(x, x) + mean_kernel(y, y) - 2 * mean_kernel(x, y) + 1e-6).sqrt()

    def step(self):
        s, a, r, s2, nd = self.data.sample()
        mean, log_std = self.enc(torch.cat([s, a], -1)).chunk(2, -1)
        std = log_std.clamp(-4, 15).exp()
        recon = torch.tanh(self.dec(torch.cat([s, mean + std * torch.randn_like(std)], -1)))
        kl = -0.5 * (1 + std.pow(2).log() - mean.pow(2) - std.pow(2)).mean(-1)
        loss_v = ((recon - a).pow(2).mean(-1) + 0.5 * kl).mean()
        self.opt_v.zero_grad(set_to_none=True)
        loss_v.backward()
        self.opt_v.step()

        with torch.no_grad():
            _, a2 = self.policy_samples(self.actor_t, s2, 10)
            x2 = torch.cat([s2.expand(10, *s2.shape), a2], -1)
            q2 = torch.stack([q(x2) for q in self.qs_t])
            soft = 0.75 * q2.min(0).values + 0.25 * q2.max(0).values
            y = r + 0.99 * nd * soft.max(0).values
        x = torch.cat([s, a], -1)
        loss_q = sum(F.mse_loss(q(x), y) for q in self.qs)
        self.opt_q.zero_grad(set_to_none=True)
        loss_q.backward()
        self.opt_q.step()

        with torch.no_grad():
            latent = torch.randn(5, s.shape[0], self.latent).clamp(-0.5, 0.5)
            vae_pre_tanh = self.dec(torch.cat([s.expand(5, *s.shape), latent], -1))
        pre_tanh, pi = self.policy_samples(self.actor, s, 5)
        xa = torch.cat([s.expand(5, *s.shape), pi], -1)
        q_pi = torch.stack([q(xa) for q in self.qs]).mean(1).min(0).values.squeeze(-1)
        mmd = self.mmd(pre_tanh, vae_pre_tanh)
        alpha = self.log_alpha.detach().clamp(-5, 10).exp()
        loss_a = (-q_pi + alpha * (mmd - 0.05)).mean()
        self.opt_a.zero_grad(set_to_none=True)
        loss_a.backward()
        self.opt_a.step()
        loss_l = -(self.log_alpha.clamp(-5, 10).exp() * (mmd.detach() - 0.05)).mean()
        self.opt_l.zero_grad(set_to_none=True)
        loss_l.backward()
        self.opt_l.step()
        soft_update((self.actor, self.actor_t), *zip(self.qs, self.qs_t))


def soft_update(*pairs, tau=0.005):
    with torch.no_grad():
        for net, target in pairs:
            torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), tau)


class Ours:
    """One method through the reproduction's own config and trainer."""

    def __init__(self, algorithm: str, run_dir: str):
        overrides = [f"task={TASK}", f"algorithm={algorithm}", "logger=none",
                     "trainer.progress_bar=false", *LINEWORLD_OVERRIDES[algorithm]]
        if algorithm == "bear":
            overrides.append("optim.warmup_steps=0")
        self.trainer = build_trainer(compose_config(overrides), run_dir, algorithm)
        self.sample = self.trainer.dataset_buffer.sample
        self.stepper = self.trainer.optimization_stepper

    def step(self):
        self.stepper.step(self.trainer, self.sample(BATCH))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few steps, < 1 min")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    reps, block = (2, 20) if args.quick else (5, 200)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        ours = {alg: Ours(alg, f"{tmp}/{alg}") for alg in ("td3bc", "prdc", "bear")}
        # Every method's buffer holds the same dataset; any one serves the plain arms.
        buffer = ours["td3bc"].trainer.dataset_buffer
        data = PlainData(buffer.storage[0 : len(buffer)])
        hidden = (64, 64)
        arms = {
            ("td3bc", "ours"): ours["td3bc"].step,
            ("prdc", "ours"): ours["prdc"].step,
            ("bear", "ours"): ours["bear"].step,
            ("td3bc", "plain"): PlainTD3BC(data, hidden).step,
            ("prdc", "plain"): PlainTD3BC(data, hidden, beta=2.0).step,
            ("bear", "plain"): PlainBEAR(data, hidden, hidden).step,
        }
        names = list(arms)
        for step in arms.values():
            for _ in range(10):
                step()
        times = {name: [] for name in names}
        for rep in range(reps):
            for name in names[rep % len(names):] + names[: rep % len(names)]:
                t0 = time.perf_counter()
                for _ in range(block):
                    arms[name]()
                times[name].append((time.perf_counter() - t0) / block * 1e3)
            print(f"  repetition {rep + 1}/{reps} done", flush=True)
    print(f"\n{TASK}, batch {BATCH}, (64, 64) networks, {reps} blocks of {block} steps per arm")
    rows = []
    for method in ("td3bc", "prdc", "bear"):
        ms_ours, ms_plain = median(times[(method, "ours")]), median(times[(method, "plain")])
        rows.append({"method": method, "ours ms/step": ms_ours, "plain ms/step": ms_plain,
                     "ours / plain": ms_ours / ms_plain})
    print_table(rows)
    for impl in ("ours", "plain"):
        per_job_s = sum(median(times[(m, impl)]) for m in ("td3bc", "prdc", "bear")) * STEPS_PER_JOB / 1e3
        minutes = JOBS_PER_METHOD * per_job_s / WORKERS / 60
        print(f"{impl}: the reproduction's gradient steps at these costs take {minutes:.1f} min "
              f"on {WORKERS} workers ({JOBS_PER_METHOD} jobs per method x {STEPS_PER_JOB} steps)")
    print(machine_line())


if __name__ == "__main__":
    main()
