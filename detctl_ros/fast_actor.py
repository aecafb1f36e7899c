"""A lower-overhead forward pass for DeterministicActor, bit-identical by construction.

nn.Module.__call__ costs a few microseconds per module (hooks, tracing checks); for a 400-300 actor at batch 1
that is about half of the forward pass. `FastActor` calls the very ATen ops the modules call, in the same
order, on the same tensors: nn.Linear.forward is torch._C._nn.linear(x, W, b), nn.ReLU is torch.relu,
nn.Tanh is torch.tanh, and policies.networks.Actor ends with `* action_scale + action_bias`. Same ops,
same inputs, same thread count -> the same bytes. Any other network shape falls back to the actor itself,
and `fast_actor` checks the two agree bit for bit on probe observations before it is used.
"""
import numpy as np
import torch


class FastActor:
    def __init__(self, actor, steps):
        self.actor = actor
        self.manifest = actor.manifest
        self.action_spec = getattr(actor, 'action_spec', {})
        self.obs_dim = actor.obs_dim
        self.steps = steps
        net = actor.network
        self.scale, self.bias = net.action_scale, net.action_bias

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (self.obs_dim,):
            raise ValueError('observation has shape %s, actor expects (%d,)' % (x.shape, self.obs_dim))
        with torch.inference_mode():
            h = torch.from_numpy(x).unsqueeze(0)
            for op, w, b in self.steps:
                h = op(h, w, b) if w is not None else op(h)
            out = (h * self.scale + self.bias)[0]
        return out.numpy().astype(np.float64)


def _plan(network):
    """[(op, weight, bias)] mirroring network.net, or None if it holds anything else."""
    from torch import nn

    from policies.networks import Actor
    if not isinstance(network, Actor) or type(network).forward is not Actor.forward:
        return None
    seq = network.net
    steps = []
    for m in seq:
        if type(m) is nn.Linear:
            steps.append((torch._C._nn.linear, m.weight.detach(), None if m.bias is None else m.bias.detach()))
        elif type(m) is nn.ReLU:
            steps.append((torch.relu, None, None))
        elif type(m) is nn.Tanh:
            steps.append((torch.tanh, None, None))
        else:
            return None
    return steps


def fast_actor(actor, probes=64, seed=0):
    """FastActor for policies.networks.Actor-shaped networks (verified on probes), else the actor itself."""
    steps = _plan(getattr(actor, 'network', None))
    if steps is None:
        return actor
    fast = FastActor(actor, steps)
    rng = np.random.default_rng(seed)
    for obs in rng.normal(0.0, 1.0, (probes, actor.obs_dim)) * rng.choice([0.1, 1.0, 10.0], (probes, 1)):
        if fast.act(obs).tobytes() != actor.act(obs).tobytes():
            return actor
    return fast
