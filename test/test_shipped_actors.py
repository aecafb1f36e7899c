"""Every shipped actor (results/actors/<env>/, and <env>-<variant>/ beside an env's default) loads as `detctl
eval` loads it, replays its verified offline episode bit for bit (on a float platform the record has a replay
for; elsewhere inside the verified band, policies.ship.check_replay), and its recorded deployment over topics
matched `detctl eval` exactly.

The demo's actor is also deployed here, one episode over topics (sim_bridge + policy_node, real processes,
loopback DDS), which must return exactly what the offline evaluation returns today. The other actors' topic
runs are `results/evaluate_actors.py`'s (their record is checked), so an actor whose weights, manifest or env
drifted from what was verified fails.
"""
import glob
import json
import os

import pytest

from policies import ddpg
from policies.actor import load_actor
from policies.cpu import float_platform
from policies.evaluate import evaluate
from policies.ship import check_replay

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(ROOT, 'results', 'actors', '*', 'manifest.json')))


def test_the_demo_actor_is_shipped():
    assert os.path.join(ROOT, 'results', 'actors', 'Hopper-v5') in SHIPPED


def offline_first_episode(actor_dir, manifest, seed):
    env = ddpg.make_eval_env(manifest)
    try:
        return evaluate(load_actor(actor_dir), env, 1, seed=seed)[0]
    finally:
        env.close()


@pytest.mark.parametrize('actor_dir', SHIPPED, ids=os.path.basename)
def test_shipped_actor_replays_its_verified_episode(actor_dir):
    manifest = json.load(open(os.path.join(actor_dir, 'manifest.json')))
    verified = json.load(open(os.path.join(actor_dir, 'verification.json')))
    name = os.path.basename(actor_dir)
    assert name == manifest['env_id'] or name.startswith(manifest['env_id'] + '-'), (name, manifest['env_id'])
    assert manifest['serve'] == {'network': 'policy' if manifest['algo'] == 'td7' else 'actor', 'dtype': 'float32'}
    # the deployment over topics returned exactly what `detctl eval` returns, every episode
    topics = verified['topics']
    assert topics['returncode'] == 0
    episodes = [line.split() for line in topics['report'] if line[:1].isdigit()]
    assert episodes and all(e[-1] == 'exact' for e in episodes), topics['report']
    # and the offline evaluation's first episode replays today
    ok, how = check_replay(verified, offline_first_episode(actor_dir, manifest, verified['offline']['seed']),
                           float_platform())
    assert ok, how


def test_demo_actor_deployed_over_topics_returns_the_offline_episode(tmp_path):
    """The shipped Hopper actor served by policy_node against a lockstep sim_bridge: its first episode's
    return (the bridge's `episodes` summary) is the offline evaluation's, bit for bit, and its length 1000."""
    from test_policy_node_lockstep import run_lockstep
    actor_dir = os.path.join(ROOT, 'results', 'actors', 'Hopper-v5')
    manifest = json.load(open(os.path.join(actor_dir, 'manifest.json')))
    seed = json.load(open(os.path.join(actor_dir, 'verification.json')))['offline']['seed']
    want = offline_first_episode(actor_dir, manifest, seed)
    policy, bridge, probe = run_lockstep(actor_dir, 'Hopper-v5', seed, str(tmp_path), manifest.get('env_kwargs'))
    try:
        assert probe.spin_until(lambda: probe.episodes or not bridge.alive(), 120), bridge.text() + policy.text()
        ep = probe.episodes[0]
        assert ep['episode'] == 0 and ep['seed'] == seed, ep
        assert ep['return'] == want and ep['length'] == 1000, (ep, want)
    finally:
        bridge.stop()
        policy.stop()


RECORD = {'offline': {'mean': 3469.7, 'std': 8.3, 'returns': [3466.87]}, 'replays': {'GenuineIntel/AVX512': 3466.87}}


def test_check_replay_is_exact_on_a_recorded_platform():
    assert check_replay(RECORD, 3466.87, 'GenuineIntel/AVX512')[0]
    ok, how = check_replay(RECORD, 3466.8700000001, 'GenuineIntel/AVX512')
    assert not ok and 'exact' in how


def test_check_replay_elsewhere_accepts_the_band_only():
    # band: max(5 * 8.3, 5 % of 3469.7) = 173.5
    assert check_replay(RECORD, 3469.42, 'AuthenticAMD/AVX2')[0]
    assert check_replay(RECORD, 3300.0, 'AuthenticAMD/AVX2')[0]
    ok, how = check_replay(RECORD, 3200.0, 'AuthenticAMD/AVX2')
    assert not ok and 'no exact replay recorded for AuthenticAMD/AVX2' in how and 'GenuineIntel/AVX512' in how
    assert not check_replay(dict(RECORD, replays={}), 9.0, 'GenuineIntel/AVX512')[0]
