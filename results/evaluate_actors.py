#!/usr/bin/env python3
"""Verify every shipped actor: offline deterministic evaluation (10 episodes, as `detctl eval`) and a
deployment through `sim_bridge` + `policy_node` over loopback DDS (the demo), topic-level return printed beside
the offline one. Writes results/actors/<name>/verification.json (<name>: the env id for the env's default
actor, <env>-<variant> for one shipped beside it).

    .venv/bin/python results/evaluate_actors.py [NAME ...] [--episodes 10] [--topic-episodes 1]
    .venv/bin/python results/evaluate_actors.py --add-replay [ENV ...]

The first offline episode is recorded under this machine's float platform (vendor/SIMD level,
policies.cpu.float_platform) for test/test_shipped_actors.py to replay bit for bit. `--add-replay` only adds
that episode for another platform to an existing record, keeping its statistics and topic run.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)


def main():
    p = argparse.ArgumentParser()
    p.add_argument('names', nargs='*', help='actor directories under results/actors (default: all)')
    p.add_argument('--episodes', type=int, default=10)
    p.add_argument('--topic-episodes', type=int, default=1)
    p.add_argument('--add-replay', action='store_true',
                   help="record this platform's first offline episode in the existing verification.json")
    args = p.parse_args()
    from policies.evaluate import evaluate
    from policies.registry import algo_module
    from policies.checkpoint import load_manifest
    from policies.cpu import float_platform
    import torch
    torch.set_num_threads(1)  # as policy_node and `detctl eval`: batch-1 matmuls round by thread count
    root = os.path.join(HERE, 'actors')
    names = args.names or sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    for name in names:
        ck = os.path.join(root, name)
        manifest = load_manifest(ck)
        env_id = manifest['env_id']
        module = algo_module(manifest['algo'])
        policy = module.load_policy(ck)
        env = module.make_eval_env(manifest)
        record = os.path.join(ck, 'verification.json')
        if args.add_replay:
            with open(record) as f:
                out = json.load(f)
            first = evaluate(policy, env, 1, seed=out['offline']['seed'])[0]
            out.setdefault('replays', {})[float_platform()] = first
            print('%s: first episode on %s: %r' % (name, float_platform(), first), flush=True)
        else:
            out = verify(env_id, ck, policy, env, args)
        with open(record, 'w') as f:
            json.dump(out, f, indent=2)


def verify(env_id, ck, policy, env, args):
    """10 offline episodes and (optionally) the demo over topics -> the verification record."""
    from policies.cpu import float_platform
    from policies.evaluate import evaluate
    t0 = time.time()
    lengths = []
    rets = evaluate(policy, env, args.episodes, seed=0, lengths=lengths)
    out = {'offline': {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets),
                       'returns': rets, 'lengths': lengths, 'seed': 0, 'wall_s': round(time.time() - t0, 1)},
           'float_platform': float_platform(), 'replays': {float_platform(): rets[0]},
           'command': ' '.join(sys.argv)}
    print('%s offline: %.1f +- %.1f over %d episodes' % (env_id, out['offline']['mean'], out['offline']['std'],
                                                         len(rets)), flush=True)
    if args.topic_episodes:
        r = subprocess.run([sys.executable, '-m', 'detctl_ros.demo', '--env', env_id, '--checkpoint', ck,
                            '--episodes', str(args.topic_episodes)], capture_output=True, text=True, timeout=900)
        print(r.stdout[-2000:], flush=True)
        out['topics'] = {'returncode': r.returncode, 'report': r.stdout.strip().splitlines()[-12:]}
    return out


if __name__ == '__main__':
    main()
