"""The served, deterministic actor: fp32 weights from a checkpoint, no noise, float64 numpy in and out.

`act` is the one forward pass every consumer uses: `detctl eval`, evaluation during training, policy_node,
sim_policy, the result scripts. So the same observation bytes give the same action bytes everywhere, and a
return over topics equals the offline one exactly.

For the MLP actors policies.networks.Actor builds, `act` runs the layers as float32 numpy (BLAS gemv):
at batch 1 the per-op dispatch of torch costs more than the arithmetic (p50 12.5 vs 70.7 us through the
torch module for the 400-300 Hopper actor on a warm core here, 27.8 vs 141.6 us on a cold one, the usual case
in a control loop that sleeps between states; benchmarks/bench_actor_forward.py). Other networks run through
torch. Either way the result is deterministic; numpy's gemv gave identical bytes with BLAS at 1 and 2 threads.
"""
import numpy as np
import torch
from torch import nn

from policies import checkpoint as ckpt
from policies.networks import Actor, build_network


def numpy_plan(network):
    """([(W, b, activation)], scale, bias) as numpy views of an Actor's float32 CPU tensors (sharing their
    memory, so later in-place changes are seen), or None for any other network (then `act` uses torch)."""
    if type(network) is not Actor or any(t.dtype != torch.float32 or t.device.type != 'cpu'
                                         for t in (*network.parameters(), *network.buffers())):
        return None
    view = lambda t: t.detach().numpy()
    layers = []
    for m in network.net:
        if type(m) is nn.Linear:
            layers.append([view(m.weight), view(m.bias), None])
        elif type(m) in (nn.ReLU, nn.Tanh) and layers and layers[-1][2] is None:  # one activation per Linear
            layers[-1][2] = 'relu' if type(m) is nn.ReLU else 'tanh'
        else:
            return None
    return [tuple(x) for x in layers], view(network.action_scale), view(network.action_bias)


def linear_view(m):
    """(W, b) of an nn.Linear as numpy views, sharing memory with the parameters."""
    view = lambda t: t.detach().numpy()
    return view(m.weight), view(m.bias)


def td7_numpy_plan(network):
    """The same float32 numpy forward for a TD7 policy (policies.sale.TD7Policy), or None."""
    from policies.sale import TD7Policy
    if type(network) is not TD7Policy or any(t.dtype != torch.float32 or t.device.type != 'cpu'
                                             for t in (*network.parameters(), *network.buffers())):
        return None
    enc = network.encoder
    encoder = None if enc is None else [linear_view(enc.zs1), linear_view(enc.zs2), linear_view(enc.zs3)]
    a = network.actor
    actor = [linear_view(a.l0), linear_view(a.l1), linear_view(a.l2), linear_view(a.l3)]
    return encoder, actor, network.action_scale.numpy(), network.action_bias.numpy()


def _avg_l1_norm(h):
    return h / max(float(np.abs(h).mean()), 1e-8)


def _elu(h):
    return np.where(h > 0, h, np.expm1(np.minimum(h, 0.0))).astype(np.float32)


def td7_numpy_act(plan, x):
    """policies.sale.TD7Policy.forward for one float32 observation, in numpy."""
    encoder, actor, scale, bias = plan
    h = actor[0][0] @ x + actor[0][1]
    h = _avg_l1_norm(h)
    if encoder is not None:
        z = _elu(encoder[0][0] @ x + encoder[0][1])
        z = _elu(encoder[1][0] @ z + encoder[1][1])
        z = _avg_l1_norm(encoder[2][0] @ z + encoder[2][1])
        h = np.concatenate([h, z])
    for W, b in actor[1:3]:
        h = W @ h + b
        np.maximum(h, 0.0, out=h)
    h = np.tanh(actor[3][0] @ h + actor[3][1])
    return (h * scale + bias).astype(np.float64)


def numpy_layers(layers, h):
    """[(W, b, activation)] applied in order to a float32 vector; activation 'relu', 'tanh' or None."""
    for W, b, activation in layers:
        h = W @ h
        h += b
        if activation == 'relu':
            np.maximum(h, 0.0, out=h)   # NaN stays NaN (as torch.relu), so it is caught downstream
        elif activation == 'tanh':
            np.tanh(h, out=h)
    return h


class DeterministicActor:
    def __init__(self, network, action_spec=None, manifest=None):
        self.network = network.eval()
        self.action_spec = action_spec or {}
        self.manifest = manifest or {}
        self.obs_dim = network.obs_dim if hasattr(network, 'obs_dim') else network.net[0].in_features
        self.plan = numpy_plan(network)
        self.td7_plan = td7_numpy_plan(network) if self.plan is None else None

    @classmethod
    def from_checkpoint(cls, path):
        tensors, manifest = ckpt.load_checkpoint(path)
        serve = (manifest.get('serve') or {}).get('network', 'actor')
        spec = manifest['networks'].get(serve)
        if spec is None:
            raise ckpt.CheckpointError('%s: manifest has no %r network to serve' % (path, serve))
        try:
            net = build_network(spec)
        except (KeyError, TypeError, ValueError) as e:
            raise ckpt.CheckpointError('%s: bad %r network spec: %s' % (path, serve, e)) from e
        ckpt.load_module_from({k: v.float() for k, v in tensors.items()}, serve, net, path)
        net.float().requires_grad_(False)
        return cls(net, manifest.get('action_spec'), manifest)

    def act(self, obs):
        """obs (obs_dim,) -> action (act_dim,) float64 in env action units. Same bytes in, same bytes out."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (self.obs_dim,):
            raise ValueError('observation has shape %s, actor expects (%d,)' % (x.shape, self.obs_dim))
        if self.plan is not None:
            layers, scale, bias = self.plan
            return (numpy_layers(layers, x) * scale + bias).astype(np.float64)
        if self.td7_plan is not None:
            return td7_numpy_act(self.td7_plan, x)
        with torch.inference_mode():
            out = self.network(torch.from_numpy(x).unsqueeze(0))[0]
        return out.numpy().astype(np.float64)


def load_actor(path):
    """The checkpoint's actor as every consumer serves it: the network's forward, plus its record of its own
    last actions and observations where the manifest says it reads them (policies.action_history; call `reset()` at each
    episode start then). DeterministicActor.from_checkpoint is the bare network forward."""
    from policies.action_history import with_memory
    return with_memory(DeterministicActor.from_checkpoint(path))
