#!/usr/bin/env python3
"""Build the continuous-control results table from shipped actors (results/actors/<env>/manifest.json).

Each row's numbers come from the actor's own manifest (deterministic evaluation written at training end, or
re-measured by `results/evaluate_actors.py`); the seed's and public anchors' numbers are quoted for
comparison. Usage:  .venv/bin/python results/collect.py > results/mujoco_table.md
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
SEED = {'Hopper-v5': ('3570.95', 'DDPG, hard sync C=50'), 'HalfCheetah-v5': ('7097.35', 'delayed DDPG + smoothing + wd'),
        'Ant-v5': ('1468.96', 'DDPG'), 'Humanoid-v5': ('3614.43', 'delayed DDPG + smoothing')}
ANCHORS = {'Hopper-v5': 'TD3 paper 3564, Zoo 3606, CleanRL 3135', 'HalfCheetah-v5': 'TD3 paper 9637, Zoo 9656',
           'Ant-v5': 'TD3 paper 4372, Zoo 5813', 'Humanoid-v5': 'Zoo TD3 5567 (2M), CleanRL 5035'}
TARGET = {'Hopper-v5': 3600, 'HalfCheetah-v5': 9600, 'Ant-v5': 5000, 'Humanoid-v5': 5000}


def rows():
    for env in SEED:
        path = os.path.join(HERE, 'actors', env, 'manifest.json')
        if not os.path.exists(path):
            yield env, None
            continue
        m = json.load(open(path))
        ver = os.path.join(HERE, 'actors', env, 'verification.json')
        if os.path.exists(ver):
            m['verified_eval'] = json.load(open(ver))['offline']
        yield env, m


def main():
    print('| env | ours (deterministic, mean ± std, episodes) | algo | env steps | seed report | public anchors | target |')
    print('|---|---|---|---|---|---|---|')
    for env, m in rows():
        seed, seed_how = SEED[env]
        if m is None:
            ours, algo, steps = 'not trained yet', '', ''
        else:
            e = m.get('verified_eval') or m.get('eval') or {}
            ours = '%.1f ± %.1f (%d)' % (e['mean'], e['std'], e['episodes']) if e else 'no evaluation'
            algo, steps = m['algo'], '%d' % m['env_steps']
        print('| %s | %s | %s | %s | %s (%s) | %s | ≥ %d |' % (env, ours, algo, steps, seed, seed_how, ANCHORS[env],
                                                          TARGET[env]))


if __name__ == '__main__':
    main()
