"""Deterministic `detctl eval` (10 episodes, seeds 0-9, the RESULTS.md protocol) of the `best` and `final`
checkpoints of every seed-ablation run that exists (results/ablations.sh), into results/ablations/evals.json,
and a table on stdout. The training-time evaluations in evals.csv use held-out seeds 10000+ instead.

    .venv/bin/python results/ablations_eval.py            # both tables
    .venv/bin/python results/ablations_eval.py --curves   # only the training-eval summary (no detctl eval)
    RUNS_ROOT=$HOME/detctl-runs .venv/bin/python results/ablations_eval.py --td7
        # TD7's ablation on HalfCheetah-v5 (results/td7.sh: TD7 and TD7 without one component each), curves
        # from results/curves/data/, into results/ablations/td7_evals.json

Also prints, from the committed curves (results/ablations/data/<env>/<run>/evals.csv), each run's best
training-time evaluation and the mean of its evaluations from 200k to 300k steps, one row per step (runs made
before the final evaluation was deduplicated log the 300k evaluation twice; it counts once).
"""
import csv
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS = [('Hopper-v5', 'ddpg-seed-C10-s0'), ('Hopper-v5', 'ddpg-seed-C50-s0'),
        ('HalfCheetah-v5', 'ddpg-seed-plain-s0'), ('HalfCheetah-v5', 'ddpg-seed-delayed-smooth-s0'),
        ('HalfCheetah-v5', 'ddpg-seed-wd0.0002-s0'), ('HalfCheetah-v5', 'ddpg-seed-wd0.001-s0'),
        ('Hopper-v5', 'a3c-s0'), ('Humanoid-v5', 'ddpg-seed-plain-s0'), ('Humanoid-v5', 'ddpg-seed-delayed-smooth-s0')]
TD7_RUNS = [('HalfCheetah-v5', 'td7-%s-s0' % v if v else 'td7-s0') for v in ('', 'nosale', 'nolap', 'nockpt', 'noclip')]


def detctl_eval(path):
    out = subprocess.run([os.path.join(ROOT, '.venv', 'bin', 'detctl'), 'eval', path, '--episodes', '10', '--json'],
                         capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, OMP_NUM_THREADS='1'))
    if out.returncode != 0:
        raise RuntimeError('detctl eval %s failed:\n%s' % (path, out.stderr[-2000:]))
    d = json.loads(out.stdout.strip().splitlines()[-1])
    return {'mean': d['mean'], 'std': d['std'], 'returns': d['returns']}


def training_evals(env, run, lo=200_000, hi=300_000, data='ablations/data'):
    """(best mean, mean over lo..hi) of a run's evals.csv, each step once (the last row of a step wins)."""
    path = os.path.join(ROOT, 'results', data, env, run, 'evals.csv')
    if not os.path.exists(path):
        return None
    by_step = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            by_step[int(row['step'])] = float(row['mean'])
    window = [m for s, m in by_step.items() if lo <= s <= hi]
    return max(by_step.values()), (sum(window) / len(window) if window else float('nan')), len(window)


def main():
    td7 = '--td7' in sys.argv[1:]
    runs, data = (TD7_RUNS, 'curves/data') if td7 else (RUNS, 'ablations/data')
    for env, run in runs:
        r = training_evals(env, run, data=data)
        if r is not None:
            print('training evals %-40s best %8.1f, mean over 200k-300k %7.0f (%d evaluations)' % (
                env + '/' + run, *r))
    if '--curves' in sys.argv[1:]:
        return 0
    dest = os.path.join(ROOT, 'results', 'ablations', 'td7_evals.json' if td7 else 'evals.json')
    results = json.load(open(dest)) if os.path.exists(dest) else {}
    for env, run in runs:
        for ckpt in ('best', 'final'):
            path = os.path.join(os.environ.get('RUNS_ROOT', os.path.join('runs', 'results')), env, run, ckpt)
            if not os.path.exists(os.path.join(ROOT, path, 'manifest.json')):
                continue
            step = json.load(open(os.path.join(ROOT, path, 'manifest.json'))).get('env_steps')
            results['%s/%s/%s' % (env, run, ckpt)] = dict(detctl_eval(path), env_steps=step)
    os.makedirs(os.path.dirname(dest), exist_ok=True)
    with open(dest + '.tmp', 'w') as f:
        json.dump(results, f, indent=1, sort_keys=True)
    os.replace(dest + '.tmp', dest)
    for key, r in sorted(results.items()):
        print('%-55s %9.1f ± %7.1f  (env steps %s)' % (key, r['mean'], r['std'], r['env_steps']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
