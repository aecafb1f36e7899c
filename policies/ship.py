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
    m['shipped_from'] = {'checkpoint': os.path.relpath(os.path.abspath(src)),
                         'weights_sha256': manifest['weights_sha256'],
                         'git_commit': manifest.get('git_commit'), 'command': manifest.get('command')}
    m.update(extra_manifest or {})
    return ckpt.save_checkpoint(out, keep, m)


def add_parser(sub):
    p = sub.add_parser('ship', help='write an actor-only copy of a checkpoint (small, for committing)')
    p.add_argument('checkpoint', help="a checkpoint (a run's best / final / stopped-*): its served network is copied")
    p.add_argument('out', help='the actor folder to write, e.g. results/actors/Hopper-v5 (replaced if present)')
    return p


def run(args):
    print(ship_actor(args.checkpoint, args.out))
    return 0


def check_replay(verification, first_return, platform):
    """A shipped actor's first offline episode today against its verification.json
    (results/evaluate_actors.py) -> (ok, message).

    Where the record holds an exact replay for this float platform (policies.cpu.float_platform) the return
    must equal it bit for bit. Elsewhere other rounding plays a different, equally good episode, so it must
    lie in the verified episodes' band, mean +- max(5 std, 5 % of |mean|): a drifted actor or env falls
    far outside it."""
    replays = verification.get('replays') or {}
    if platform in replays:
        want = replays[platform]
        return first_return == want, 'exact replay on %s: got %r, recorded %r' % (platform, first_return, want)
    off = verification['offline']
    band = max(5 * off['std'], 0.05 * abs(off['mean']))
    ok = abs(first_return - off['mean']) <= band
    return ok, ('no exact replay recorded for %s (recorded: %s): got %r, band %.1f +- %.1f'
                % (platform, ', '.join(sorted(replays)) or 'none', first_return, off['mean'], band))
