#!/usr/bin/env python3
"""Build the continuous-control results table from shipped actors (results/actors/<env>/manifest.json).

Each row's numbers come from the actor's own manifest (deterministic evaluation written at training end, or
re-measured by `results/evaluate_actors.py`); the seed's and public anchors' numbers are quoted for
comparison. Usage:  .venv/bin/python results/collect.py           (print the table)
                    .venv/bin/python results/collect.py --write   (replace it in RESULTS.md, after its marker)
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SEED = {'Hopper-v5': ('3570.95', 'DDPG, hard sync C=50'),
        'HalfCheetah-v5': ('7097.35', 'delayed DDPG + smoothing + wd'),
        'Ant-v5': ('1468.96', 'DDPG'), 'Humanoid-v5': ('3614.43', 'delayed DDPG + smoothing')}
ANCHORS = {'Hopper-v5': 'TD3 paper 3564, Zoo 3606, CleanRL 3135', 'HalfCheetah-v5': 'TD3 paper 9637, Zoo 9656',
           'Ant-v5': 'TD3 paper 4372, Zoo 5813', 'Humanoid-v5': 'Zoo TD3 5567 (2M), CleanRL 5035'}
TARGET = {'Hopper-v5': 3600, 'HalfCheetah-v5': 9600, 'Ant-v5': 5000, 'Humanoid-v5': 5000}


def _load(name):
    path = os.path.join(HERE, 'actors', name, 'manifest.json')
    if not os.path.exists(path):
        return None
    m = json.load(open(path))
    ver = os.path.join(HERE, 'actors', name, 'verification.json')
    if os.path.exists(ver):
        m['verified_eval'] = json.load(open(ver))['offline']
    return m


def rows():
    """(env, actor directory name, manifest or None): each env's default actor (results/actors/<env>), then
    the ones shipped beside it (results/actors/<env>-<variant>)."""
    root = os.path.join(HERE, 'actors')
    for env in SEED:
        yield env, env, _load(env)
        for name in sorted(n for n in os.listdir(root) if n.startswith(env + '-')):
            m = _load(name)
            if m is not None:
                yield env, name, m


MARKER = '<!-- collect.py output -->'


def table():
    out = ['| env | ours (deterministic, mean ± std, episodes) | algo | env steps | seed report | public anchors '
           '| target |',
           '|---|---|---|---|---|---|---|']
    for env, name, m in rows():
        seed, seed_how = SEED[env]
        if m is None:
            ours, algo, steps = 'not trained yet', '', ''
        else:
            e = m.get('verified_eval') or m.get('eval') or {}
            ours = '%.1f ± %.1f (%d)' % (e['mean'], e['std'], e['episodes']) if e else 'no evaluation'
            algo, steps = m['algo'], '%d' % m['env_steps']
        label = env if name == env else '%s (`%s`)' % (env, name)
        out.append('| %s | %s | %s | %s | %s (%s) | %s | ≥ %d |' % (label, ours, algo, steps, seed, seed_how,
                                                                  ANCHORS[env], TARGET[env]))
    return out


def write(path):
    """Replace the table right after MARKER in `path` (the lines starting with '|')."""
    lines = open(path).read().split('\n')
    at = lines.index(MARKER) + 1
    end = at
    while end < len(lines) and lines[end].startswith('|'):
        end += 1
    lines[at:end] = table()
    with open(path + '.tmp', 'w') as f:
        f.write('\n'.join(lines))
    os.replace(path + '.tmp', path)


def main():
    if '--write' in sys.argv[1:]:
        write(os.path.join(os.path.dirname(HERE), 'RESULTS.md'))
    else:
        print('\n'.join(table()))


if __name__ == '__main__':
    main()
