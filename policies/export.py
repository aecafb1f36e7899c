"""`detctl export CHECKPOINT --onnx`: the served actor as an ONNX graph, and an onnxruntime actor to serve it.

The ONNX file records the checkpoint's weights hash in its metadata; `load_onnx_actor` refuses a file whose
hash does not match the checkpoint next to it, so a stale export can never be served by mistake.
onnxruntime runs single-threaded with sequential execution (deterministic for a given build); its outputs
agree with the torch actor within float32 rounding, which `export` measures and prints.
"""
import io
import os

import numpy as np

from policies import checkpoint as ckpt
from policies.checkpoint import write_bytes_atomic

ONNX_NAME = 'actor.onnx'
OPSET = 17


def export_onnx(checkpoint, out=None):
    """Write the checkpoint's actor to `out` (default <checkpoint>/actor.onnx) atomically; returns the path."""
    import torch
    from policies.actor import DeterministicActor
    actor = DeterministicActor.from_checkpoint(checkpoint)   # the network: its input includes any action history
    manifest = actor.manifest
    out = out or os.path.join(checkpoint, ONNX_NAME)
    dummy = torch.zeros(1, actor.obs_dim, dtype=torch.float32)
    buf = io.BytesIO()
    # The TorchScript exporter needs no extra packages and maps Linear/ReLU/Tanh one to one.
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        torch.onnx.export(actor.network, (dummy,), buf, dynamo=False, opset_version=OPSET,
                          input_names=['obs'], output_names=['action'],
                          dynamic_axes={'obs': {0: 'batch'}, 'action': {0: 'batch'}})
    import onnx
    model = onnx.load_from_string(buf.getvalue())
    meta = {'detctl.weights_sha256': manifest['weights_sha256'], 'detctl.env_id': str(manifest.get('env_id')),
            'detctl.algo': str(manifest.get('algo')), 'detctl.obs_dim': str(actor.obs_dim)}
    for k, v in meta.items():
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(model)
    write_bytes_atomic(out, model.SerializeToString())
    return out


class OnnxActor:
    """Same interface as policies.actor.DeterministicActor, served by onnxruntime on one thread."""

    def __init__(self, onnx_path, manifest):
        import onnxruntime as ort
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(onnx_path, opts, providers=['CPUExecutionProvider'])
        meta = self.session.get_modelmeta().custom_metadata_map
        if meta.get('detctl.weights_sha256') != manifest.get('weights_sha256'):
            raise ckpt.CheckpointError('%s was exported from other weights (sha256 %s, checkpoint has %s); '
                                       're-run detctl export' % (onnx_path, meta.get('detctl.weights_sha256'),
                                                                  manifest.get('weights_sha256')))
        self.manifest = manifest
        self.action_spec = manifest.get('action_spec') or {}
        self.obs_dim = int(meta['detctl.obs_dim'])
        self.path = onnx_path

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (self.obs_dim,):
            raise ValueError('observation has shape %s, actor expects (%d,)' % (x.shape, self.obs_dim))
        out = self.session.run(None, {'obs': x[None]})[0][0]
        return out.astype(np.float64)


def load_onnx_actor(checkpoint, onnx_path=None, memory=True):
    """The ONNX-served actor; with `memory`, wrapped as policies.actor.load_actor wraps the torch one (an actor
    that reads its last actions keeps their record). The full checkpoint is validated too."""
    # the full checkpoint is validated (hash, shapes) even though the weights come from the ONNX file
    _, manifest = ckpt.load_checkpoint(checkpoint)
    onnx_path = onnx_path or os.path.join(checkpoint, ONNX_NAME)
    if not os.path.isfile(onnx_path):
        raise ckpt.CheckpointError('%s is missing: run `detctl export %s --onnx` first' % (onnx_path, checkpoint))
    try:
        actor = OnnxActor(onnx_path, manifest)
    except ckpt.CheckpointError:
        raise
    except Exception as e:  # onnxruntime raises its own types for unreadable graphs
        raise ckpt.CheckpointError('%s is not a loadable ONNX model: %s' % (onnx_path, e)) from e
    if not memory:
        return actor
    from policies.action_history import with_memory
    return with_memory(actor, manifest)


def compare(checkpoint, onnx_path=None, samples=1000, seed=0):
    """Max |torch - onnxruntime| over random observations (scaled like real ones), absolute and relative."""
    from policies.actor import DeterministicActor
    ref = DeterministicActor.from_checkpoint(checkpoint)   # both bare: the same inputs, history included
    ort_actor = load_onnx_actor(checkpoint, onnx_path, memory=False)
    rng = np.random.default_rng(seed)
    worst_abs, worst_rel = 0.0, 0.0
    for _ in range(samples):
        obs = rng.normal(0.0, 1.0, ref.obs_dim) * rng.choice([0.1, 1.0, 10.0])
        a, b = ref.act(obs), ort_actor.act(obs)
        diff = np.abs(a - b)
        worst_abs = max(worst_abs, float(diff.max()))
        worst_rel = max(worst_rel, float((diff / np.maximum(np.abs(a), 1e-6)).max()))
    return worst_abs, worst_rel


def add_parser(sub):
    p = sub.add_parser('export', help='export a checkpoint\'s actor (ONNX)')
    p.add_argument('checkpoint')
    p.add_argument('--onnx', action='store_true', help='write an ONNX graph (the only format so far)')
    p.add_argument('--out', help='output file (default <checkpoint>/actor.onnx)')
    p.add_argument('--check', type=int, default=1000, metavar='N',
                   help='compare the served forward and onnxruntime on N random observations (0 = skip)')
    return p


def run(args):
    if not args.onnx:
        raise SystemExit('detctl export: choose a format (--onnx)')
    out = export_onnx(args.checkpoint, args.out)
    print(out)
    if args.check:
        worst_abs, worst_rel = compare(args.checkpoint, out, samples=args.check)
        print('onnxruntime vs the served forward (DeterministicActor.act) over %d observations: '
              'max abs diff %.3g, max rel diff %.3g' % (args.check, worst_abs, worst_rel))
    return 0
