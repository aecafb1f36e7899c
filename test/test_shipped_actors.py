"""Every shipped actor (results/actors/<env>/) loads as `detctl eval` loads it, replays its verified offline
episode bit for bit, and its recorded deployment over topics matched `detctl eval` exactly.

The topic-level run itself is `results/evaluate_actors.py` (and `make demo`); here its record is checked and
the offline half is re-run, so an actor whose weights, manifest or env drifted from what was verified fails.
"""
import glob
import json
import os

import pytest

from policies import ddpg
from policies.actor import load_actor
from policies.evaluate import evaluate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(ROOT, 'results', 'actors', '*', 'manifest.json')))


def test_the_demo_actor_is_shipped():
    assert os.path.join(ROOT, 'results', 'actors', 'Hopper-v5') in SHIPPED


@pytest.mark.parametrize('actor_dir', SHIPPED, ids=os.path.basename)
def test_shipped_actor_replays_its_verified_episode(actor_dir):
    manifest = json.load(open(os.path.join(actor_dir, 'manifest.json')))
    verified = json.load(open(os.path.join(actor_dir, 'verification.json')))
    assert manifest['env_id'] == os.path.basename(actor_dir)
    assert manifest['serve'] == {'network': 'actor', 'dtype': 'float32'}
    # the deployment over topics returned exactly what `detctl eval` returns, every episode
    topics = verified['topics']
    assert topics['returncode'] == 0
    episodes = [line.split() for line in topics['report'] if line[:1].isdigit()]
    assert episodes and all(e[-1] == 'exact' for e in episodes), topics['report']
    # and the offline evaluation's first episode replays bit for bit today
    env = ddpg.make_eval_env(manifest)
    try:
        returns = evaluate(load_actor(actor_dir), env, 1, seed=verified['offline']['seed'])
    finally:
        env.close()
    assert returns[0] == verified['offline']['returns'][0]
