"""Overlay the parity runs (results/parity/data/td3-<path>-s<seed>) and print the numbers a verdict rests on.

Run:  .venv/bin/python results/parity/plot_parity.py   -> results/parity/parity.png + a table on stdout
"""
import glob
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

from policies.logger import read_csv  # noqa: E402 - importable once sys.path names the checkout
from policies.plot import plot_runs  # noqa: E402 - importable once sys.path names the checkout

LABELS = {'bf16': 'fast bf16', 'fp32': 'fast fp32', 'off': 'plain fp32'}


def main():
    runs = sorted(d for d in glob.glob(os.path.join(HERE, 'data', 'td3-*-s*')) if os.path.isdir(d))
    if not runs:
        raise SystemExit('no runs under %s/data yet (results/parity/run_parity.sh writes them)' % HERE)
    labels = []
    table = []
    for d in runs:
        _, path, seed = os.path.basename(d).split('-')
        labels.append('%s %s' % (LABELS.get(path, path), seed))
        eps = read_csv(os.path.join(d, 'episodes.csv'))
        evals = read_csv(os.path.join(d, 'evals.csv')) if os.path.exists(os.path.join(d, 'evals.csv')) else []
        steps = int(eps[-1]['step']) if eps else 0
        recent = np.mean([float(r['return']) for r in eps[-20:]]) if eps else float('nan')
        table.append((path, seed, steps, recent, evals))
    common = min(t[2] for t in table)
    out = os.path.join(HERE, 'parity.png')
    plot_runs(runs, out, smooth=20, labels=labels,
              title='TD3 Hopper-v5: fast bf16 vs plain fp32 update (common horizon %d steps)' % common)
    print('%-8s %-4s %8s %14s  %s' % ('path', 'seed', 'steps', 'train ret@20', 'eval mean by step (5 episodes)'))
    for path, seed, steps, recent, evals in table:
        print('%-8s %-4s %8d %14.1f  %s' % (path, seed, steps, recent, ' '.join(
            '%d:%.0f' % (int(e['step']), float(e['mean'])) for e in evals)))
    # Same-horizon comparison: evals at steps every run has reached, averaged over seeds per path.
    by_path = {}
    for path, seed, steps, recent, evals in table:
        for e in evals:
            if int(e['step']) <= common:
                by_path.setdefault(path, {}).setdefault(int(e['step']), []).append(float(e['mean']))
    for path, per_step in sorted(by_path.items()):
        print('%-8s mean over seeds: %s' % (path, ' '.join('%d:%.0f(n=%d)' % (s, np.mean(v), len(v))
                                                           for s, v in sorted(per_step.items()))))
    # Reference: SB3's TD3 with the same settings (sb3_td3_hopper.py), evaluated the same way.
    for d in sorted(glob.glob(os.path.join(HERE, 'data', 'sb3-s*'))):
        evals = read_csv(os.path.join(d, 'evals.csv'))
        print('%-8s %-4s %8d %14s  %s' % ('sb3', os.path.basename(d).split('-')[1], int(evals[-1]['step']), '-',
                                         ' '.join('%d:%.0f' % (int(e['step']), float(e['mean'])) for e in evals)))
    print(out)


if __name__ == '__main__':
    main()
