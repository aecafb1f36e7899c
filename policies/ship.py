"""Actor-only copies of checkpoints for shipping (results/actors/<env>/): fp32 actor weights + manifest,
no critics, optimiser state or replay, so they stay small enough to commit."""
import os

from policies import checkpoint as ckpt


def ship_actor(src, out, extra_manifest=None):
    tensors, manifest = ckpt.load_checkpoint(src)
    serve = (manifest.get('serve') or {}).get('network', 'actor')
    keep = {k: v.float() for k, v in tensors.items() if k.startswith(serve + '.')}
    if not keep:
        raise ckpt.CheckpointError('%s has no %r tensors to ship' % (src, serve))
    m = {k: v for k, v in manifest.items() if k not in ('tensors', 'weights_sha256', 'files', 'format', 'version')}
    m['networks'] = {serve: manifest['networks'][serve]}
    m['resumable'] = False
    m['shipped_from'] = {'checkpoint': os.path.relpath(os.path.abspath(src)), 'weights_sha256': manifest['weights_sha256'],
                         'git_commit': manifest.get('git_commit'), 'command': manifest.get('command')}
    m.update(extra_manifest or {})
    return ckpt.save_checkpoint(out, keep, m)


def add_parser(sub):
    p = sub.add_parser('ship', help='write an actor-only copy of a checkpoint (small, for committing)')
    p.add_argument('checkpoint')
    p.add_argument('out')
    return p


def run(args):
    print(ship_actor(args.checkpoint, args.out))
    return 0
