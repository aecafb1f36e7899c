"""The served, deterministic actor: fp32 weights from a checkpoint, no noise, float64 numpy in and out."""
import numpy as np
import torch

from policies import checkpoint as ckpt
from policies.networks import build_network


class DeterministicActor:
    def __init__(self, network, action_spec=None, manifest=None):
        self.network = network.eval()
        self.action_spec = action_spec or {}
        self.manifest = manifest or {}
        self.obs_dim = network.net[0].in_features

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
        with torch.inference_mode():
            out = self.network(torch.from_numpy(x).unsqueeze(0))[0]
        return out.numpy().astype(np.float64)


def load_actor(path):
    return DeterministicActor.from_checkpoint(path)
