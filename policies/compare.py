"""`detctl compare`: deterministic (DDPG/TD3) vs stochastic (A3C) control on one task and step budget.

The seed's Section 5 claims deterministic actor-critics do at least as well as their stochastic
counterparts; this puts numbers on it. Either compare finished runs:

    detctl compare runs/Hopper-v5/td3-s0-... runs/Hopper-v5/a3c-s0-... --out compare.png

or train every algorithm on the same env and budget first, then compare:

    detctl compare --env Hopper-v5 --algos ddpg,td3,a3c --total-steps 200000 --out-dir runs/compare-hopper

Prints a Markdown table (final deterministic evaluation, best evaluation, mean of the last training
episodes, steps/s) and writes one plot with every run's evaluation and smoothed training return overlaid.
"""
import json
import os
import time

import numpy as np

from policies.config import load_config, merge, read_yaml
from policies.logger import read_csv


def add_parser(sub):
    p = sub.add_parser('compare', help='DDPG/TD3 vs A3C (or any runs) on the same task and budget: table + plot')
    p.add_argument('run_dirs', nargs='*', help='finished run directories (each with config.yaml, episodes.csv)')
    p.add_argument('--env', help='train first: Gymnasium env id (e.g. Hopper-v5)')
    p.add_argument('--algos', default='ddpg,td3,a3c', help='train first: comma-separated algorithm names')
    p.add_argument('--total-steps', type=int, help='train first: the common env-step budget')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='train first: override for every algorithm (eval_every=10000) or one (td3:learning_starts=500)')
    p.add_argument('--out-dir', help='train first: where the runs go (default runs/compare-<env>-<time>)')
    p.add_argument('--out', default='compare.png', help='overlaid plot (PNG)')
    p.add_argument('--table', help='also write the table here (Markdown)')
    p.add_argument('--last', type=int, default=10, help='training episodes averaged for "last train return"')
    p.add_argument('--smooth', type=int, default=10)
    p.add_argument('--allow-mismatch', action='store_true', help='compare runs of different envs/budgets anyway')
    return p


def train_all(env_id, algos, total_steps, seed, sets, out_dir):
    """Train each algorithm with the same env, budget and seed; returns the run directories."""
    from policies.registry import algo_module
    dirs = []
    for algo in algos:
        # 'KEY=VALUE' applies to every algorithm, 'ALGO:KEY=VALUE' to that one only.
        mine = [x.split(':', 1)[1] if ':' in x.split('=', 1)[0] else x for x in sets
                if ':' not in x.split('=', 1)[0] or x.split(':', 1)[0] == algo]
        cfg = load_config(algo, env_id, None, mine)
        cfg['total_steps'] = int(total_steps)
        cfg['seed'] = int(seed)
        run_dir = os.path.join(out_dir, algo)
        cfg = merge(cfg, {'run_dir': run_dir, 'resume': None, 'command': 'detctl compare', 'progress': True})
        algo_module(algo).train(cfg)
        dirs.append(run_dir)
    return dirs


def summarize(run_dir, last=10):
    cfg_path = os.path.join(run_dir, 'config.yaml')
    ep_path = os.path.join(run_dir, 'episodes.csv')
    for p in (cfg_path, ep_path):
        if not os.path.exists(p):
            raise FileNotFoundError('%s is missing (is %s a detctl run directory?)' % (p, run_dir))
    cfg = read_yaml(cfg_path)
    episodes = read_csv(ep_path)
    evals_path = os.path.join(run_dir, 'evals.csv')
    evals = read_csv(evals_path) if os.path.exists(evals_path) else []
    manifest = {}
    mpath = os.path.join(run_dir, 'final', 'manifest.json')
    if os.path.exists(mpath):
        with open(mpath) as f:
            manifest = json.load(f)
    rets = [float(r['return']) for r in episodes]
    final = manifest.get('eval') or (
        {'mean': float(evals[-1]['mean']), 'std': float(evals[-1]['std'])} if evals else None)
    wall = float(episodes[-1]['wall_s']) if episodes and episodes[-1].get('wall_s') else None
    steps = int(manifest.get('env_steps') or (int(float(episodes[-1]['step'])) if episodes else 0))
    return {
        'run_dir': run_dir, 'algo': cfg.get('algo', '?'), 'env_id': cfg.get('env_id', '?'),
        'budget': int(cfg.get('total_steps', 0)), 'steps': steps, 'episodes': len(rets),
        'final_mean': final['mean'] if final else None, 'final_std': final['std'] if final else None,
        'best_eval': max(float(r['mean']) for r in evals) if evals else None,
        'last_train': float(np.mean(rets[-last:])) if rets else None,
        'steps_per_s': steps / wall if wall else None,
        'deterministic': cfg.get('algo') in ('ddpg', 'td3'),
        'curve_steps': [float(r['step']) for r in episodes], 'curve_returns': rets,
        'eval_steps': [float(r['step']) for r in evals], 'eval_means': [float(r['mean']) for r in evals],
    }


def _fmt(x, spec='%.1f'):
    return '-' if x is None else spec % x


def table(rows, last):
    lines = ['| algo | policy | env | budget | env steps | final eval (deterministic) | best eval | '
             'last-%d train return | steps/s |' % last, '|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        final = '-' if r['final_mean'] is None else '%.1f +- %.1f' % (r['final_mean'], r['final_std'])
        lines.append('| %s | %s | %s | %d | %d | %s | %s | %s | %s |' % (
            r['algo'], 'deterministic' if r['deterministic'] else 'stochastic (eval: mean action)', r['env_id'],
            r['budget'], r['steps'], final, _fmt(r['best_eval']), _fmt(r['last_train']),
            _fmt(r['steps_per_s'], '%.0f')))
    return '\n'.join(lines)


def plot(rows, out, smooth, title):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from policies.plot import _moving_average
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, r in enumerate(rows):
        color = 'C%d' % k
        if r['curve_returns']:
            ax.plot(r['curve_steps'], _moving_average(r['curve_returns'], smooth), color=color, alpha=0.4, lw=1,
                    label='%s train (MA%d)' % (r['algo'], smooth))
        if r['eval_means']:
            ax.plot(r['eval_steps'], r['eval_means'], color=color, lw=2, marker='o', ms=3, label='%s eval' % r['algo'])
    ax.set_xlabel('env steps')
    ax.set_ylabel('episode return')
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def run(args):
    run_dirs = list(args.run_dirs)
    if args.env:
        if not args.total_steps:
            raise SystemExit('detctl compare --env needs --total-steps (the common budget)')
        out_dir = args.out_dir or os.path.join('runs', 'compare-%s-%s' % (args.env, time.strftime('%Y%m%d-%H%M%S')))
        algos = [a.strip() for a in args.algos.split(',') if a.strip()]
        run_dirs += train_all(args.env, algos, args.total_steps, args.seed, args.set, out_dir)
    if len(run_dirs) < 2:
        raise SystemExit('detctl compare: give at least two run directories, or --env/--total-steps to train them')
    rows = [summarize(d, args.last) for d in run_dirs]
    envs, budgets = {r['env_id'] for r in rows}, {r['budget'] for r in rows}
    if (len(envs) > 1 or len(budgets) > 1) and not args.allow_mismatch:
        raise SystemExit('detctl compare: runs differ in env %s or budget %s; a fair comparison needs the same '
                         '(use --allow-mismatch to compare anyway)' % (sorted(envs), sorted(budgets)))
    text = table(rows, args.last)
    print(text)
    if args.table:
        with open(args.table, 'w') as f:
            f.write(text + '\n')
    title = '%s, %s steps: deterministic vs stochastic control' % ('/'.join(sorted(envs)),
                                                                  '/'.join(str(b) for b in sorted(budgets)))
    print(plot(rows, args.out, args.smooth, title))
    return 0
