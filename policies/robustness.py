"""Robustness matrix: an actor's deterministic return with one perturbation of its env at a time.

Each row evaluates the actor as `detctl eval` does (policies.evaluate.evaluate: episode i reset with seed + i,
the served float32 forward, one torch thread), in the env its manifest names, wrapped in
policies.randomization.DomainRandomization with one fixed perturbation:

- observation noise sigma = 1 % / 5 % of each element's std, that std measured on the nominal row's own
  episodes (every observation of every nominal step; the same episodes the nominal return is reported on);
- action delay of 1 / 2 control steps (the action from k steps before is applied; zero for the first k);
- every body's mass and inertia x 0.8 / 1.2; every geom's friction x 0.7 / 1.3.

The same seeds in every row: the initial states are the nominal ones, only the perturbation differs.
Rows measured elsewhere (realtime over topics, detctl_ros.robustness) join through `row`.
"""
import csv
import os

import numpy as np

from policies.randomization import DomainRandomization, find_randomization

PERTURBATIONS = (
    ('nominal', {}),
    ('obs noise 1%', {'obs_noise': 0.01}),
    ('obs noise 5%', {'obs_noise': 0.05}),
    ('action delay 1', {'action_delay': 1}),
    ('action delay 2', {'action_delay': 2}),
    ('mass x0.8', {'mass_scale': 0.8}),
    ('mass x1.2', {'mass_scale': 1.2}),
    ('friction x0.7', {'friction_scale': 0.7}),
    ('friction x1.3', {'friction_scale': 1.3}),
)


def row(name, returns, nominal_mean=None, note=''):
    """One table row: the statistics of `returns` and their mean as a percentage of the nominal mean."""
    r = np.asarray(returns, dtype=np.float64)
    mean = float(r.mean())
    pct = 100.0 * mean / nominal_mean if nominal_mean else (100.0 if nominal_mean is None else float('nan'))
    return {'perturbation': name, 'episodes': int(r.size), 'mean': mean, 'std': float(r.std()),
            'min': float(r.min()), 'max': float(r.max()), 'pct_of_nominal': pct,
            'returns': [float(x) for x in r], 'note': note}


def evaluate_matrix(policy, make_env, episodes=5, seed=0, perturbations=PERTURBATIONS, log=None):
    """{'rows': [row, ...], 'obs_std': [...]}. `make_env()` builds the actor's nominal env; the first
    perturbation must be the nominal one (it measures the observation std the noise rows scale by)."""
    from policies.evaluate import evaluate
    if not perturbations or perturbations[0][1]:
        raise ValueError('the first perturbation must be the nominal one ({}), not %r' % (perturbations[:1],))
    rows, obs_std = [], None
    for name, settings in perturbations:
        env = DomainRandomization(make_env(), obs_std=obs_std, **settings)
        try:
            returns = evaluate(policy, env, episodes, seed=seed)
            if obs_std is None:   # the nominal row: its clean observations give each element's std
                obs_std = find_randomization(env).running.std()
        finally:
            env.close()
        rows.append(row(name, returns, rows[0]['mean'] if rows else None))
        if log:
            log(format_row(rows[-1]))
    return {'rows': rows, 'obs_std': obs_std.tolist()}


HEADER = '%-26s %10s %9s %10s %11s' % ('perturbation', 'mean', 'std', 'min', '% nominal')


def format_row(r):
    return '%-26s %10.1f %9.1f %10.1f %10.1f%%' % (r['perturbation'], r['mean'], r['std'], r['min'],
                                                   r['pct_of_nominal'])


def format_table(rows):
    return '\n'.join([HEADER] + [format_row(r) for r in rows])


def markdown_table(rows, title=None):
    lines = (['### %s' % title, ''] if title else []) + [
        '| perturbation | mean | std | min | % of nominal |', '|---|---|---|---|---|']
    for r in rows:
        lines.append('| %s%s | %.1f | %.1f | %.1f | %.1f %% |' % (
            r['perturbation'], ' (%s)' % r['note'] if r['note'] else '', r['mean'], r['std'], r['min'],
            r['pct_of_nominal']))
    return '\n'.join(lines) + '\n'


CSV_FIELDS = ('perturbation', 'episodes', 'mean', 'std', 'min', 'max', 'pct_of_nominal', 'returns', 'note')


def write_csv(rows, path):
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({**r, 'returns': ' '.join('%.3f' % x for x in r['returns'])})
    return path


def read_csv(path):
    with open(path, newline='') as f:
        out = []
        for r in csv.DictReader(f):
            r = dict(r)
            for k in ('mean', 'std', 'min', 'max', 'pct_of_nominal'):
                r[k] = float(r[k])
            r['episodes'] = int(r['episodes'])
            r['returns'] = [float(x) for x in r['returns'].split()]
            out.append(r)
        return out


def plot_matrix(rows, path, title):
    """Bar per perturbation: mean return, std as the error bar, every episode as a dot, nominal dashed."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = [r['perturbation'] for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.75 * len(rows) + 2), 4.0))
    ax.bar(x, [r['mean'] for r in rows], yerr=[r['std'] for r in rows], capsize=3,
           color=['tab:gray' if i == 0 else 'tab:blue' for i in range(len(rows))])
    for i, r in enumerate(rows):
        ax.plot(np.full(len(r['returns']), i), r['returns'], 'k.', markersize=3)
        ax.annotate('%.0f%%' % r['pct_of_nominal'], (i, max(r['mean'], 0.0)), ha='center', va='bottom',
                    fontsize=7, xytext=(0, 2), textcoords='offset points')
    ax.axhline(rows[0]['mean'], color='tab:gray', linestyle='--', linewidth=0.8)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=35, ha='right', fontsize=8)
    ax.set_ylabel('episode return')
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(result, out_dir, stem, title):
    """<out_dir>/<stem>.csv, .md and .png; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, stem)
    rows = result['rows']
    write_csv(rows, base + '.csv')
    with open(base + '.md', 'w') as f:
        f.write(markdown_table(rows, title))
    plot_matrix(rows, base + '.png', title)
    return [base + '.csv', base + '.md', base + '.png']


def summary_markdown(tables):
    """{env_id: rows} -> one markdown table: per perturbation, each actor's mean return and % of nominal."""
    envs = list(tables)
    names = []
    for rows in tables.values():
        names += [r['perturbation'] for r in rows if r['perturbation'] not in names]
    lines = ['| perturbation | ' + ' | '.join(envs) + ' |', '|---|' + '---|' * len(envs)]
    for name in names:
        cells = []
        for env in envs:
            r = next((r for r in tables[env] if r['perturbation'] == name), None)
            cells.append('' if r is None else '%.0f (%.0f %%)' % (r['mean'], r['pct_of_nominal']))
        lines.append('| %s | %s |' % (name, ' | '.join(cells)))
    return '\n'.join(lines) + '\n'


def main(argv=None):
    """python -m policies.robustness summary A.csv B.csv ...: the actors' matrices side by side (markdown)."""
    import argparse
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument('what', choices=('summary',))
    p.add_argument('csv', nargs='+')
    args = p.parse_args(argv)
    tables = {os.path.splitext(os.path.basename(c))[0]: read_csv(c) for c in args.csv}
    print(summary_markdown(tables), end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
