"""SALE: state-action representation learning (Fujimoto et al. 2023, "For SALE"), TD7's networks.

    zs  = AvgL1Norm(f(s))              state encoder f: s -> 2 ELU layers -> zs_dim
    zsa = g(zs, a)                     state-action encoder g: [zs, a] -> 2 ELU layers -> zs_dim
    encoder loss = || g(f(s), a) - f(s')_{no grad} ||^2        (zsa predicts the next state's embedding)
    AvgL1Norm(x) = x / max(mean_i |x_i|, eps)

    actor  pi(s, zs)         = tanh(W3 relu(W2 relu(W1 [AvgL1Norm(W0 s), zs])))
    critic Q_k(s, a, zsa, zs) = W3 elu(W2 elu(W1 [AvgL1Norm(W0 [s, a]), zsa, zs]))    k = 1, 2

With zs_dim = 0 (SALE off) the embeddings are absent and actor and critic read s (and a) only; the
AvgL1Norm of their first layer stays.

`TD7Policy` is the served network: the state encoder and the actor in one module, observation in and action
in env units out, so `DeterministicActor`, ONNX export and policy_node treat it like any actor.
"""
import math

import torch
import torch.nn.functional as F
from torch import nn


def avg_l1_norm(x, eps=1e-8):
    return x / x.abs().mean(dim=-1, keepdim=True).clamp(min=eps)


class StateEncoder(nn.Module):
    """f(s) -> zs."""

    def __init__(self, obs_dim, zs_dim, hidden):
        super().__init__()
        self.zs1 = nn.Linear(obs_dim, hidden)
        self.zs2 = nn.Linear(hidden, hidden)
        self.zs3 = nn.Linear(hidden, zs_dim)

    def forward(self, obs):
        h = F.elu(self.zs1(obs))
        h = F.elu(self.zs2(h))
        return avg_l1_norm(self.zs3(h))


class StateActionEncoder(nn.Module):
    """g(zs, a) -> zsa (no normalisation: it regresses onto the next zs)."""

    def __init__(self, act_dim, zs_dim, hidden):
        super().__init__()
        self.zsa1 = nn.Linear(zs_dim + act_dim, hidden)
        self.zsa2 = nn.Linear(hidden, hidden)
        self.zsa3 = nn.Linear(hidden, zs_dim)

    def forward(self, zs, act):
        h = F.elu(self.zsa1(torch.cat([zs, act], dim=-1)))
        h = F.elu(self.zsa2(h))
        return self.zsa3(h)


class Encoder(nn.Module):
    def __init__(self, obs_dim, act_dim, zs_dim=256, hidden=256):
        super().__init__()
        self.state = StateEncoder(obs_dim, zs_dim, hidden)
        self.state_action = StateActionEncoder(act_dim, zs_dim, hidden)

    def zs(self, obs):
        return self.state(obs)

    def zsa(self, zs, act):
        return self.state_action(zs, act)


class SaleActor(nn.Module):
    """pi(s, zs) in [-1, 1]^act_dim (the agent trains on normalised actions)."""

    def __init__(self, obs_dim, act_dim, zs_dim=256, hidden=256):
        super().__init__()
        self.l0 = nn.Linear(obs_dim, hidden)
        self.l1 = nn.Linear(hidden + zs_dim, hidden)
        self.l2 = nn.Linear(hidden, hidden)
        self.l3 = nn.Linear(hidden, act_dim)

    def forward(self, obs, zs=None):
        h = avg_l1_norm(self.l0(obs))
        if zs is not None:
            h = torch.cat([h, zs], dim=-1)
        h = F.relu(self.l1(h))
        h = F.relu(self.l2(h))
        return torch.tanh(self.l3(h))


class TwinCritic(nn.Module):
    """Both critics in one module, their weights stacked (2, in, out) so each layer is one batched matmul.

    Initialised as nn.Linear is: U(-1/sqrt(in), 1/sqrt(in)) for weights and biases. forward -> (batch, 2)."""

    def __init__(self, obs_dim, act_dim, zs_dim=256, hidden=256):
        super().__init__()
        sizes = [(obs_dim + act_dim, hidden), (hidden + 2 * zs_dim, hidden), (hidden, hidden), (hidden, 1)]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in sizes:
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(2, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs, act, zsa=None, zs=None):
        w, b = self.weights, self.biases
        h = avg_l1_norm(torch.matmul(torch.cat([obs, act], dim=-1), w[0]) + b[0])      # (2, batch, hidden)
        if zs is not None:
            emb = torch.cat([zsa, zs], dim=-1)
            h = torch.cat([h, emb.expand(2, *emb.shape)], dim=-1)
        h = F.elu(torch.baddbmm(b[1], h, w[1]))
        h = F.elu(torch.baddbmm(b[2], h, w[2]))
        return torch.baddbmm(b[3], h, w[3]).squeeze(-1).t()


class TD7Policy(nn.Module):
    """Observation -> action in env units: the actor reading the (fixed) state encoder's zs."""

    def __init__(self, obs_dim, act_dim, zs_dim=256, enc_hidden=256, hidden=256, action_low=None, action_high=None):
        super().__init__()
        self.encoder = StateEncoder(obs_dim, zs_dim, enc_hidden) if zs_dim else None
        self.actor = SaleActor(obs_dim, act_dim, zs_dim, hidden)
        low = torch.as_tensor(action_low if action_low is not None else [-1.0] * act_dim, dtype=torch.float32)
        high = torch.as_tensor(action_high if action_high is not None else [1.0] * act_dim, dtype=torch.float32)
        self.register_buffer('action_scale', (high - low) / 2)
        self.register_buffer('action_bias', (high + low) / 2)

    @property
    def obs_dim(self):
        return self.actor.l0.in_features

    def forward(self, obs):
        zs = self.encoder(obs) if self.encoder is not None else None
        return self.actor(obs, zs) * self.action_scale + self.action_bias


def td7_policy_spec(obs_dim, act_dim, zs_dim, enc_hidden, hidden, low, high):
    return {'type': 'td7_policy', 'obs_dim': int(obs_dim), 'act_dim': int(act_dim), 'zs_dim': int(zs_dim),
            'enc_hidden': int(enc_hidden), 'hidden': int(hidden),
            'action_low': [float(x) for x in low], 'action_high': [float(x) for x in high]}


BUILDERS = {
    'td7_policy': lambda s: TD7Policy(s['obs_dim'], s['act_dim'], s['zs_dim'], s['enc_hidden'], s['hidden'],
                                      s['action_low'], s['action_high']),
}
