"""Networks for the DQN family and A3C, each built from a JSON spec kept in the checkpoint manifest.

Bodies: the Nature CNN for stacked 84x84 frames (filter counts configurable; uint8 in, scaled here) and an
MLP for vectors (RAM bytes are scaled by 1/255 via `input_scale`). Heads: Q values (plain or dueling)
and actor-critic (categorical logits or Gaussian mean + state-independent log-std, plus a value).
Registered in policies.networks.build_network under 'q_network' and 'actor_critic'.
"""
import torch
from torch import nn


class NatureCNN(nn.Module):
    """Mnih et al. 2015 conv stack: 32x8x8/4 -> 64x4x4/2 -> 64x3x3/1 (channels configurable), flattened."""

    def __init__(self, in_channels=4, channels=(32, 64, 64), kernels=(8, 4, 3), strides=(4, 2, 1), size=84):
        super().__init__()
        layers, c = [], in_channels
        for out, k, s in zip(channels, kernels, strides):
            layers += [nn.Conv2d(c, out, k, s), nn.ReLU()]
            c = out
            size = (size - k) // s + 1
        self.net = nn.Sequential(*layers, nn.Flatten())
        self.out_dim = c * size * size
        # NHWC ("channels_last") weights and activations: oneDNN's CPU convolutions run ~1.3x faster that way
        # here (a batch-32 DQN update 38.7 -> 29.8 ms on one core). Same math; Flatten still reads (C, H, W).
        self.net.to(memory_format=torch.channels_last)

    def forward(self, x):
        # uint8 frames in (scaling here keeps the replay uint8); made NHWC while still 1 byte per value
        return self.net(x.contiguous(memory_format=torch.channels_last).float() * (1.0 / 255.0))


class MLPBody(nn.Module):
    def __init__(self, in_dim, hidden, activation='relu', input_scale=1.0):
        super().__init__()
        act = {'relu': nn.ReLU, 'tanh': nn.Tanh}[activation]
        layers, d = [], in_dim
        for h in hidden:
            layers += [nn.Linear(d, h), act()]
            d = h
        self.net = nn.Sequential(*layers)
        self.input_scale = float(input_scale)
        self.out_dim = d

    def forward(self, x):
        return self.net(x.float() * self.input_scale)


def build_body(spec):
    if spec['body'] == 'cnn':
        return NatureCNN(spec['in_channels'], spec['channels'], spec['kernels'], spec['strides'], spec['size'])
    if spec['body'] == 'mlp':
        return MLPBody(spec['in_dim'], spec['hidden'], spec.get('activation', 'relu'), spec.get('input_scale', 1.0))
    raise ValueError('unknown network body %r' % spec['body'])


def dueling_combine(value, advantage):
    """Q(s,a) = V(s) + A(s,a) - mean_a' A(s,a')   (Wang et al. 2016, eq. 9; the seed's eq. 5)."""
    return value + advantage - advantage.mean(dim=1, keepdim=True)


def _stream(in_dim, head_hidden, out_dim):
    if head_hidden:
        return nn.Sequential(nn.Linear(in_dim, head_hidden), nn.ReLU(), nn.Linear(head_hidden, out_dim))
    return nn.Linear(in_dim, out_dim)


class QNetwork(nn.Module):
    """Q(s, .) for n discrete actions. dueling=True splits into value and advantage streams after the body
    (each with its own `head_hidden` layer, as Wang et al. do for the Nature CNN)."""

    def __init__(self, spec):
        super().__init__()
        self.body = build_body(spec)
        n, h = spec['n_actions'], spec.get('head_hidden', 0)
        self.dueling = bool(spec['dueling'])
        if self.dueling:
            self.value = _stream(self.body.out_dim, h, 1)
            self.advantage = _stream(self.body.out_dim, h, n)
        else:
            self.q = _stream(self.body.out_dim, h, n)

    def forward(self, obs):
        z = self.body(obs)
        if self.dueling:
            return dueling_combine(self.value(z), self.advantage(z))
        return self.q(z)


class ActorCritic(nn.Module):
    """Shared body, a policy head and a value head. Discrete: categorical logits. Continuous: Gaussian with
    mean from the net and a learned state-independent log-std (A3C paper's MuJoCo setting, simplified)."""

    def __init__(self, spec):
        super().__init__()
        self.body = build_body(spec)
        d = self.body.out_dim
        h = spec.get('head_hidden', 0)
        if h:  # e.g. the A3C paper's 256-unit FC layer after the conv stack
            self.body = nn.Sequential(self.body, nn.Linear(d, h), nn.ReLU())
            d = h
        self.continuous = spec['action'] == 'gaussian'
        self.pi = nn.Linear(d, spec['act_dim'])
        self.v = nn.Linear(d, 1)
        if self.continuous:
            self.log_std = nn.Parameter(torch.full((spec['act_dim'],), float(spec.get('init_log_std', -0.5))))

    def forward(self, obs):
        z = self.body(obs)
        return self.pi(z), self.v(z).squeeze(-1)

    def distribution(self, head):
        if self.continuous:
            return torch.distributions.Normal(head, self.log_std.exp().expand_as(head))
        return torch.distributions.Categorical(logits=head)


def body_spec(obs_shape, cfg, obs_kind):
    """Network body spec from an observation shape and config: 'pixels' -> CNN, 'ram'/'vector' -> MLP."""
    if obs_kind == 'pixels':
        return {'body': 'cnn', 'in_channels': int(obs_shape[0]), 'size': int(obs_shape[-1]),
                'channels': [int(c) for c in cfg['cnn_channels']],
                'kernels': [int(k) for k in cfg['cnn_kernels']],
                'strides': [int(s) for s in cfg['cnn_strides']]}
    dim = 1
    for s in obs_shape:
        dim *= int(s)
    return {'body': 'mlp', 'in_dim': dim, 'hidden': [int(h) for h in cfg['hidden']],
            'activation': cfg['activation'], 'input_scale': 1.0 / 255.0 if obs_kind == 'ram' else 1.0}


BUILDERS = {
    'q_network': QNetwork,
    'actor_critic': ActorCritic,
}
