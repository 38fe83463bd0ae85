"""Shared builders: tiny networks and hand-built datasets with known answers."""

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

torch.set_num_threads(1)


class ConstantActor(nn.Module):
    """pi(s) = w * s + b, with w and b set by hand."""

    def __init__(self, obs_dim: int, act_dim: int, weight: float = 0.0, bias: float = 0.0):
        super().__init__()
        self.linear = nn.Linear(obs_dim, act_dim)
        with torch.no_grad():
            self.linear.weight.fill_(weight)
            self.linear.bias.fill_(bias)

    def forward(self, observation):
        return self.linear(observation)


class Critic(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 16):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim + act_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, observation, action):
        return self.net(torch.cat([observation, action], -1))


def make_actor(obs_dim, act_dim, weight=0.0, bias=0.0, obs_key="observation", act_key="action"):
    return TensorDictModule(ConstantActor(obs_dim, act_dim, weight, bias), [obs_key], [act_key])


def make_mlp_actor(obs_dim, act_dim, obs_key="observation", act_key="action"):
    net = nn.Sequential(nn.Linear(obs_dim, 16), nn.ReLU(), nn.Linear(16, act_dim), nn.Tanh())
    return TensorDictModule(net, [obs_key], [act_key])


def make_critic(obs_dim, act_dim, obs_key="observation", act_key="action"):
    return TensorDictModule(Critic(obs_dim, act_dim), [obs_key, act_key], ["state_action_value"])


def transitions(observation, action, seed=0, obs_key="observation", act_key="action"):
    """A dataset of transitions with random next states, rewards and done flags."""
    g = torch.Generator().manual_seed(seed)
    n = observation.shape[0]
    terminated = torch.rand(n, 1, generator=g) < 0.1
    return TensorDict(
        {
            obs_key: observation,
            act_key: action,
            "next": TensorDict(
                {
                    obs_key: observation + 0.1 * torch.randn(observation.shape, generator=g),
                    "reward": torch.randn(n, 1, generator=g),
                    "done": terminated.clone(),
                    "terminated": terminated,
                },
                batch_size=[n],
            ),
        },
        batch_size=[n],
    )


def count_backend_queries(transform):
    """Counts the queries that reach the transform's index (in full or within a bound)."""
    calls = []
    search = transform._index.search

    def counting(queries, *args):
        calls.append(queries.shape[0])
        return search(queries, *args)

    transform._index.search = counting
    return calls
