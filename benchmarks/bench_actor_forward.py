"""Batch-1 actor forward: the served numpy path (DeterministicActor.act) vs the torch module, hot and cold.

"hot" calls back to back; "cold" sleeps 0.7 ms between calls, as a control loop does between two states
(caches and the core's state are then no longer warm, which on this machine costs several times the hot
time). Both in the same invocation, one thread, the shipped Hopper 400-300 actor by default; several
checkpoints are measured one after the other (e.g. a TD3 and a TD7 policy, whose served forward also runs its
state encoder).

    .venv/bin/python benchmarks/bench_actor_forward.py [--checkpoint results/actors/Hopper-v5 ...] [--calls 2000]
"""
import argparse
import os
import sys
import time

import numpy as np
import torch

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--checkpoint', nargs='+', default=[os.path.join(REPO, 'results', 'actors', 'Hopper-v5')])
    ap.add_argument('--calls', type=int, default=2000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for path in args.checkpoint:
        measure(path, args.calls)


def measure(path, calls):
    from policies.actor import DeterministicActor
    actor = DeterministicActor.from_checkpoint(path)   # the network's forward alone (input: any action history too)
    obs = np.random.default_rng(0).normal(size=(calls, actor.obs_dim))

    def torch_forward(o):
        with torch.inference_mode():
            return actor.network(torch.from_numpy(o.astype(np.float32)).unsqueeze(0))[0].numpy().astype(np.float64)

    served = actor.manifest['networks'][actor.manifest.get('serve', {}).get('network', 'actor')]
    print('%s actor %s, %s, hidden %s, 1 thread, %d calls each' % (
        actor.manifest['algo'], path, served['type'], served['hidden'], calls))
    res = {}
    for name, f in (('numpy (served)', actor.act), ('torch module', torch_forward)):
        for mode in ('hot', 'cold'):
            ts = []
            for o in obs:
                t = time.perf_counter_ns()
                f(o)
                ts.append(time.perf_counter_ns() - t)
                if mode == 'cold':
                    time.sleep(0.0007)
            res[name, mode] = np.percentile(ts[100:], 50) / 1e3
            print('  %-15s %-4s p50 %6.1f us  p99 %6.1f us' % (name, mode, res[name, mode],
                                                              np.percentile(ts[100:], 99) / 1e3))
    for mode in ('hot', 'cold'):
        print('ratio torch/numpy %s: %.2fx' % (mode, res['torch module', mode] / res['numpy (served)', mode]))


if __name__ == '__main__':
    main()
