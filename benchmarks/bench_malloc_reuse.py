"""What `policies.cpu.keep_freed_memory` (glibc mallopt, set by every training process) buys a DQN update.

Each child process fills a frame replay, then times batch-32 DDDQN updates on sampled batches, the way
`detctl train` runs them, with glibc's default malloc behaviour and with `keep_freed_memory()`, side by
side in one invocation. Prints ms per update, minor page faults and kernel (system) time per update.
Run:  .venv/bin/python benchmarks/bench_malloc_reuse.py [--updates 150] [--threads 1] [--profile fast nature]
"""
import argparse
import json
import resource
import subprocess
import sys
import time

PROFILES = {   # network settings on top of the Pong config: the `fast` profile's, and the Nature CNN's
    'fast': ('fast', []),
    'nature': (None, ['n_step=3']),
}


def child(args):
    import numpy as np
    import torch
    from policies.config import load_config
    from policies.cpu import keep_freed_memory
    from policies.dqn import DQN, q_network_spec
    from policies.frame_replay import FrameReplay
    applied = keep_freed_memory() if args.reuse else False
    torch.set_num_threads(args.threads)
    profile, sets = PROFILES[args.profile[0]]
    cfg = load_config('dddqn', 'PongNoFrameskip-v4', profile, sets + ['batch_size=32'])
    agent = DQN(q_network_spec(cfg, (4, 84, 84), 6, 'pixels'), cfg)
    replay = FrameReplay(50_000, frame_shape=(84, 84), stack=4, seed=1, n_step=cfg['n_step'], gamma=cfg['gamma'])
    rng = np.random.default_rng(0)
    replay.start_episode(rng.integers(0, 255, (4, 84, 84), dtype=np.uint8))
    frame = rng.integers(0, 255, (4, 84, 84), dtype=np.uint8)
    for i in range(30_000):
        replay.add(int(i % 6), float(i % 3 == 0), frame, False)
    for _ in range(10):
        agent.update(replay.sample(32))
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    for _ in range(args.updates):
        agent.update(replay.sample(32))
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    n = args.updates
    print(json.dumps({'applied': applied, 'ms': wall / n * 1e3, 'faults': (r1.ru_minflt - r0.ru_minflt) / n,
                      'sys_ms': (r1.ru_stime - r0.ru_stime) / n * 1e3}))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--updates', type=int, default=150)
    p.add_argument('--threads', type=int, default=1)
    p.add_argument('--profile', nargs='+', default=['fast', 'nature'], choices=sorted(PROFILES))
    p.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    p.add_argument('--reuse', action='store_true', help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        return child(args)
    print('batch-32 DDDQN updates on sampled Pong-shaped batches, %d updates, %d thread(s)' % (
        args.updates, args.threads))
    print('%-8s %-22s %10s %14s %12s' % ('network', 'malloc', 'ms/update', 'faults/update', 'sys ms/upd'))
    for profile in args.profile:
        rows = {}
        for reuse in (False, True):
            cmd = [sys.executable, __file__, '--child', '--profile', profile, '--updates', str(args.updates),
                   '--threads', str(args.threads)] + (['--reuse'] if reuse else [])
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode:
                sys.exit("child failed:\n" + out.stderr)
            rows[reuse] = r = json.loads(out.stdout.strip().splitlines()[-1])
            label = 'keep_freed_memory' + ('' if r['applied'] else ' (not applied)') if reuse else 'glibc default'
            print('%-8s %-22s %10.1f %14.0f %12.1f' % (profile, label, r['ms'], r['faults'], r['sys_ms']))
        print('%-8s speed-up x%.2f' % (profile, rows[False]['ms'] / rows[True]['ms']))


if __name__ == '__main__':
    main()
