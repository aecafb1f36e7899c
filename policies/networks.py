"""Networks, each buildable from a JSON spec stored in the checkpoint manifest (`build_network`)."""
import torch
from torch import nn

ACTIVATIONS = {'relu': nn.ReLU, 'tanh': nn.Tanh, 'elu': nn.ELU}


def mlp(sizes, activation='relu', output_activation=None):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    if output_activation:
        layers.append(ACTIVATIONS[output_activation]())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy mu(s): MLP -> tanh -> affine map onto the action box [low, high]."""

    def __init__(self, obs_dim, act_dim, hidden=(400, 300), action_low=None, action_high=None,
                 activation='relu'):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, act_dim], activation, 'tanh')
        low = torch.as_tensor(action_low if action_low is not None else [-1.0] * act_dim, dtype=torch.float32)
        high = torch.as_tensor(action_high if action_high is not None else [1.0] * act_dim, dtype=torch.float32)
        # Buffers, so they travel with the weights and cannot disagree with them.
        self.register_buffer('action_scale', (high - low) / 2)
        self.register_buffer('action_bias', (high + low) / 2)

    def forward(self, obs):
        return self.net(obs) * self.action_scale + self.action_bias


class Critic(nn.Module):
    """Q(s, a) as an MLP over the concatenation [s, a]."""

    def __init__(self, obs_dim, act_dim, hidden=(400, 300), activation='relu'):
        super().__init__()
        self.net = mlp([obs_dim + act_dim, *hidden, 1], activation)

    def forward(self, obs, act):
        return self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)


def actor_spec(obs_dim, act_dim, hidden, low, high, activation='relu'):
    return {'type': 'actor', 'obs_dim': int(obs_dim), 'act_dim': int(act_dim), 'hidden': [int(h) for h in hidden],
            'activation': activation, 'action_low': [float(x) for x in low],
            'action_high': [float(x) for x in high]}


def critic_spec(obs_dim, act_dim, hidden, activation='relu'):
    return {'type': 'critic', 'obs_dim': int(obs_dim), 'act_dim': int(act_dim), 'hidden': [int(h) for h in hidden],
            'activation': activation}


BUILDERS = {
    'actor': lambda s: Actor(s['obs_dim'], s['act_dim'], s['hidden'], s['action_low'], s['action_high'],
                             s.get('activation', 'relu')),
    'critic': lambda s: Critic(s['obs_dim'], s['act_dim'], s['hidden'], s.get('activation', 'relu')),
}


def build_network(spec):
    """Network from a manifest spec; other modules register their types in BUILDERS."""
    kind = spec.get('type') if isinstance(spec, dict) else None
    if kind in ('q_network', 'actor_critic') and kind not in BUILDERS:
        from policies.networks_discrete import BUILDERS as discrete  # DQN family / A3C (CNN, RAM MLP)
        BUILDERS.update(discrete)
    if kind == 'td7_policy' and kind not in BUILDERS:
        from policies.sale import BUILDERS as sale  # TD7: state encoder + actor
        BUILDERS.update(sale)
    if kind not in BUILDERS:
        raise ValueError('unknown network type %r (known: %s)' % (kind, ', '.join(sorted(BUILDERS))))
    return BUILDERS[kind](spec)
