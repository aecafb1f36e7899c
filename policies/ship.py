"""Actor-only copies of checkpoints for shipping (results/actors/<env>/): fp32 actor weights + manifest,
no critics, optimiser state or replay, so they stay small enough to commit.

Given several checkpoints of one run, the copy holds their served networks' weight average (a "soup" of
policy checkpoints, as stochastic weight averaging takes it): an actor of its own, to be measured like any
other candidate (docs/robustness.md has what it did on the randomised Hopper)."""
import os

import torch

from policies import checkpoint as ckpt

# what the averaged checkpoints must share: their actor is only defined for one env, spec and input layout
SAME = ('algo', 'env_id', 'env_kwargs', 'observation_spec', 'action_spec', 'action_history', 'observation_history',
        'preprocessing', 'serve')
# fields of the last source's manifest that describe that checkpoint alone, not an average
ONE_SOURCE = ('eval', 'live_policy_of', 'shipped_from')


def _served(src):
    tensors, manifest = ckpt.load_checkpoint(src)
    serve = (manifest.get('serve') or {}).get('network', 'actor')
    keep = {k: v for k, v in tensors.items() if k.startswith(serve + '.')}
    if not keep:
        raise ckpt.CheckpointError('%s has no %r tensors to ship' % (src, serve))
    return serve, keep, manifest


def _average(srcs, served):
    """The served networks' element-wise mean (in float64, so n copies of one network average to itself)."""
    (serve, first, manifest), rest = served[0], served[1:]
    for src, (other_serve, tensors, other) in zip(srcs[1:], rest):
        for key in SAME:
            if other.get(key) != manifest.get(key):
                raise ckpt.CheckpointError('cannot average %s with %s: their %s differ (%r, %r)'
                                           % (srcs[0], src, key, manifest.get(key), other.get(key)))
        if other_serve != serve or other['networks'].get(serve) != manifest['networks'].get(serve):
            raise ckpt.CheckpointError('cannot average %s with %s: their served networks differ' % (srcs[0], src))
        if {k: tuple(v.shape) for k, v in tensors.items()} != {k: tuple(v.shape) for k, v in first.items()}:
            raise ckpt.CheckpointError('cannot average %s with %s: their tensors differ in name or shape'
                                       % (srcs[0], src))
    out = {}
    for k, v in first.items():
        stack = [v] + [tensors[k] for _, tensors, _ in rest]
        if v.is_floating_point():
            out[k] = (sum(t.double() for t in stack) / len(stack)).to(v.dtype)
        elif all(torch.equal(t, v) for t in stack):
            out[k] = v
        else:
            raise ckpt.CheckpointError('cannot average %s: its non-float tensor %s differs between checkpoints'
                                       % (', '.join(map(str, srcs)), k))
    return out


def _source(src, manifest):
    return {'checkpoint': os.path.relpath(os.path.abspath(src)), 'weights_sha256': manifest['weights_sha256'],
            'git_commit': manifest.get('git_commit'), 'command': manifest.get('command')}


def _refuse_overwriting(srcs, out):
    """`detctl ship a b c` (OUT forgotten) must not replace checkpoint c with the average of a and b."""
    if os.path.realpath(out) in {os.path.realpath(s) for s in srcs}:
        raise ckpt.CheckpointError('%s is one of the checkpoints to ship; name another folder to write' % out)
    if os.path.isfile(os.path.join(out, 'manifest.json')):
        try:
            resumable = ckpt.load_manifest(out).get('resumable')
        except ckpt.CheckpointError:
            resumable = False
        if resumable:
            raise ckpt.CheckpointError('%s holds a resumable checkpoint; ship to another folder (or remove it first)'
                                       % out)


def ship_actor(src, out, extra_manifest=None):
    """Write the served network of checkpoint `src` (or the weight average of a list of checkpoints) as an
    actor-only checkpoint at `out`; returns `out`. An average keeps the last source's manifest (its config,
    env_steps, episodes) less what describes that checkpoint alone (ONE_SOURCE), and lists every source
    in `averaged_from`."""
    srcs = [src] if isinstance(src, (str, os.PathLike)) else list(src)
    if not srcs:
        raise ckpt.CheckpointError('no checkpoint to ship')
    _refuse_overwriting(srcs, out)
    served = [_served(s) for s in srcs]
    serve, _, manifest = served[-1]
    keep = {k: v.float() for k, v in (_average(srcs, served) if len(srcs) > 1 else served[0][1]).items()}
    m = {k: v for k, v in manifest.items() if k not in ('tensors', 'weights_sha256', 'files', 'format', 'version')}
    m['networks'] = {serve: manifest['networks'][serve]}
    m['resumable'] = False
    if len(srcs) == 1:
        m['shipped_from'] = _source(srcs[0], manifest)
    else:
        for key in ONE_SOURCE:
            m.pop(key, None)
        m['eval'] = None
        m['averaged_from'] = [dict(_source(s, mf), env_steps=mf.get('env_steps'))
                              for s, (_, _, mf) in zip(srcs, served)]
    m.update(extra_manifest or {})
    return ckpt.save_checkpoint(out, keep, m)


def add_parser(sub):
    p = sub.add_parser('ship', help='write an actor-only copy of a checkpoint, or the average of several '
                                    '(small, for committing)')
    p.add_argument('checkpoint', nargs='+',
                   help="a checkpoint (a run's best / final / stopped-*): its served network is copied; several "
                        "of one run: their weights are averaged")
    p.add_argument('out', help='the actor folder to write, e.g. results/actors/Hopper-v5 (replaced if present)')
    return p


def run(args):
    print(ship_actor(args.checkpoint if len(args.checkpoint) > 1 else args.checkpoint[0], args.out))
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
