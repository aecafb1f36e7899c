#!/usr/bin/env python3
"""Verify every shipped actor: offline deterministic evaluation (10 episodes, as `detctl eval`) and a
deployment through `sim_bridge` + `policy_node` over loopback DDS (the demo), topic-level return printed beside
the offline one. Writes results/actors/<env>/verification.json.

    .venv/bin/python results/evaluate_actors.py [ENV ...] [--episodes 10] [--topic-episodes 1]
"""
import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)


def main():
    p = argparse.ArgumentParser()
    p.add_argument('envs', nargs='*')
    p.add_argument('--episodes', type=int, default=10)
    p.add_argument('--topic-episodes', type=int, default=1)
    args = p.parse_args()
    from policies.evaluate import evaluate
    from policies.registry import algo_module
    from policies.checkpoint import load_manifest
    import torch
    torch.set_num_threads(1)  # as policy_node and `detctl eval`: batch-1 matmuls round by thread count
    root = os.path.join(HERE, 'actors')
    envs = args.envs or sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    for env_id in envs:
        ck = os.path.join(root, env_id)
        manifest = load_manifest(ck)
        module = algo_module(manifest['algo'])
        policy = module.load_policy(ck)
        env = module.make_eval_env(manifest)
        t0 = time.time()
        lengths = []
        rets = evaluate(policy, env, args.episodes, seed=0, lengths=lengths)
        out = {'offline': {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets),
                           'returns': rets, 'lengths': lengths, 'seed': 0, 'wall_s': round(time.time() - t0, 1)},
               'hardware': platform.processor() or platform.machine(), 'command': ' '.join(sys.argv)}
        print('%s offline: %.1f +- %.1f over %d episodes' % (env_id, out['offline']['mean'], out['offline']['std'],
                                                             len(rets)), flush=True)
        if args.topic_episodes:
            r = subprocess.run([sys.executable, '-m', 'detctl_ros.demo', '--env', env_id, '--checkpoint', ck,
                                '--episodes', str(args.topic_episodes)], capture_output=True, text=True, timeout=900)
            print(r.stdout[-2000:], flush=True)
            out['topics'] = {'returncode': r.returncode, 'report': r.stdout.strip().splitlines()[-12:]}
        with open(os.path.join(ck, 'verification.json'), 'w') as f:
            json.dump(out, f, indent=2)


if __name__ == '__main__':
    main()
