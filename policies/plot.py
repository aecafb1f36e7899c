"""Learning-curve plots: return vs env steps (episodes + evaluations) and losses, runs overlaid."""
import os

import numpy as np

from policies.config import ConfigError, read_yaml
from policies.logger import read_csv


def _eval_label(run_dir):
    """How the run's evaluations act: 'deterministic', or DQN's epsilon-greedy (its eval_epsilon)."""
    try:
        eps = read_yaml(os.path.join(run_dir, 'config.yaml')).get('eval_epsilon')
    except ConfigError:   # not readable: say nothing rather than guess
        return 'eval'
    return 'eval, epsilon %g' % eps if eps else 'eval, deterministic'


def _moving_average(x, w):
    if w <= 1 or len(x) < w:
        return np.asarray(x, dtype=float)
    c = np.cumsum(np.insert(np.asarray(x, dtype=float), 0, 0.0))
    out = (c[w:] - c[:-w]) / w
    return np.concatenate([np.asarray(x[:w - 1], dtype=float).cumsum() / np.arange(1, w), out])


def _col(rows, key):
    return np.array([float(r[key]) for r in rows if r.get(key) not in (None, '')])


def plot_runs(run_dirs, out, smooth=10, title=None, labels=None):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    loss_keys = []
    runs = []
    for i, d in enumerate(run_dirs):
        label = (labels[i] if labels else None) or os.path.basename(os.path.normpath(d))
        ep = os.path.join(d, 'episodes.csv')
        if not os.path.exists(ep):
            raise FileNotFoundError('%s has no episodes.csv (is it a detctl run directory?)' % d)
        r = {'label': label, 'eval_label': _eval_label(d), 'episodes': read_csv(ep)}
        for name in ('evals', 'losses'):
            p = os.path.join(d, name + '.csv')
            r[name] = read_csv(p) if os.path.exists(p) else []
        for k in (r['losses'][0].keys() if r['losses'] else []):
            if k != 'step' and k not in loss_keys:
                loss_keys.append(k)
        runs.append(r)
    n = 1 + len(loss_keys)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4), squeeze=False)
    axes = axes[0]
    for k, r in enumerate(runs):
        color = 'C%d' % k
        eps = r['episodes']
        if eps:
            axes[0].plot(_col(eps, 'step'), _moving_average(_col(eps, 'return'), smooth), color=color, alpha=0.45,
                         lw=1, label='%s (train, MA%d)' % (r['label'], smooth))
        if r['evals']:
            axes[0].plot(_col(r['evals'], 'step'), _col(r['evals'], 'mean'), color=color, lw=2, marker='o', ms=3,
                         label='%s (%s)' % (r['label'], r['eval_label']))
        for j, key in enumerate(loss_keys):
            rows = [x for x in r['losses'] if x.get(key) not in (None, '')]
            if rows:
                axes[1 + j].plot(_col(rows, 'step'), _col(rows, key), color=color, lw=1, label=r['label'])
    axes[0].set_xlabel('env steps')
    axes[0].set_ylabel('episode return')
    axes[0].legend(fontsize=7)
    for j, key in enumerate(loss_keys):
        axes[1 + j].set_xlabel('env steps')
        axes[1 + j].set_ylabel(key)
        if key.endswith('loss') and key.startswith('critic'):
            axes[1 + j].set_yscale('log')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
