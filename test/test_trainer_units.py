"""policies/online.py, the trainer's pure logic: checks, per-source accounting, update schedule, persistence."""
import json
import os

import numpy as np
import pytest
import torch

from policies.config import load_config
from policies.online import OnlineLearner, SourceStats, keep_newest, train_offline

ENV_ID = 'InvertedPendulum-v5'


def cfg(**over):
    c = load_config('td3', ENV_ID, sets=['hidden=[16,16]', 'batch_size=8', 'learning_starts=20', 'buffer_size=500'])
    c.update(over)
    return c


def tr(index, obs_dim=4, act_dim=1, reward=1.0, terminated=False, truncated=False, action=0.5, obs=None, session=0):
    rng = np.random.default_rng(index)
    o = rng.normal(size=obs_dim) if obs is None else obs
    return {'obs': o, 'action': np.full(act_dim, action), 'reward': reward, 'next_obs': rng.normal(size=obs_dim),
            'terminated': terminated, 'truncated': truncated, 'episode': 0, 'step': index, 'index': index,
            'stamp_ns': index * 40_000_000, 'session': session}


def test_checks_reject_bad_transitions_and_never_insert_them():
    L = OnlineLearner(cfg())
    bad = {
        'wrong_size': tr(0, obs_dim=5),
        'non_finite': tr(0, obs=np.array([0.0, np.nan, 0.0, 0.0])),
        'action_out_of_range': tr(0, action=3.5),  # InvertedPendulum ctrl range is [-3, 3]
    }
    for reason, t in bad.items():
        assert L.offer('/a', t) == reason
    assert len(L.buffer) == 0 and L.inserted == 0
    assert L.offer('/a', tr(0)) is None and L.offer('/a', tr(1)) is None
    assert L.offer('/a', tr(1)) == 'duplicate'  # same index again: a re-sent message is not a new sample
    assert len(L.buffer) == 2
    assert {k: v for k, v in L.rejected.items() if v} == {
        'wrong_size': 1, 'non_finite': 1, 'action_out_of_range': 1, 'duplicate': 1}


def test_source_stats_gaps_late_join_and_restart():
    s = SourceStats()
    for i in (0, 1, 2, 5, 6):  # 3 and 4 lost
        s.take(tr(i))
    assert (s.received, s.published, s.missing, s.gaps) == (5, 7, 2, 1)
    s.take(tr(0))  # the bridge restarted: numbering starts again, the earlier process's transitions still count
    s.take(tr(1))
    assert (s.restarts, s.received, s.published, s.missing) == (1, 7, 9, 2)
    late = SourceStats()
    late.take(tr(10))  # subscribed after 10 transitions had gone by: not lost by us, counted apart
    late.take(tr(12))  # ... then one lost while subscribed
    assert (late.received, late.published, late.before_join, late.missing, late.gaps) == (2, 13, 10, 1, 1)
    ep = SourceStats()
    for i in range(3):
        ep.take(tr(i, reward=2.0, terminated=(i == 2)))
    assert ep.episodes == 1 and list(ep.returns) == [6.0] and ep.ep_return == 0.0


def test_bridge_restart_is_told_by_its_session_id_whatever_index_comes_first():
    L = OnlineLearner(cfg())
    for i in range(50):
        assert L.offer('/a', tr(i, session=7)) is None
    assert L.offer('/a', tr(30, session=7)) == 'duplicate'  # the same session again: a re-sent message
    # restarted bridge (new id) that stepped before discovery matched: its first transition here is index 12;
    # without ids that would be refused as a duplicate until the index passed 50
    for i in range(12, 20):
        assert L.offer('/a', tr(i, session=9)) is None
    s = L.sources['/a']
    assert (s.restarts, s.received, s.published, s.before_join, s.missing) == (1, 58, 70, 12, 0)
    assert L.offer('/a', tr(15, session=9)) == 'duplicate'
    # a trainer restart reloads the accounting, session included: the same bridge is not a new session
    again = SourceStats()
    again.load(s.state())
    assert again.check_index(20, 9) is None and again.check_index(19, 9) == 'duplicate'
    again.take(tr(20, session=9))
    assert again.restarts == 1 and again.published == 71


def test_updates_follow_warmup_and_ratio():
    L = OnlineLearner(cfg(), utd=0.5)
    for i in range(20):
        L.offer('/a', tr(i))
    assert L.updates_due() == 0  # learning_starts=20 reached only now: nothing owed yet
    assert L.updates_due(pending=lambda: 4) == 2
    for i in range(20, 40):
        L.offer('/a', tr(i))
    assert L.updates_due() == 10  # (40 - 20) * 0.5
    for _ in range(4):
        L.update()
    assert L.updates == 4 and L.updates_due() == 6
    # pacing counts what is received but still queued as if it were in replay
    assert L.updates_due(pending=lambda: 10) == 11
    assert set(L.losses()) >= {'critic_loss', 'q_mean'}


def test_persist_restore_continues_counts_and_weights(tmp_path):
    L = OnlineLearner(cfg())
    for i in range(60):
        L.offer('/a', tr(i, terminated=(i % 25 == 24)))
    L.offer('/a', tr(70))           # gap of 9
    L.offer('/b', tr(0, obs_dim=3))  # rejected
    for _ in range(12):
        L.update()
    path = L.persist(str(tmp_path / 'learner'))
    R = OnlineLearner(cfg())
    R.restore(path)
    assert (len(R.buffer), R.inserted, R.updates) == (61, 61, 12)
    assert R.agent.actor_updates == L.agent.actor_updates
    a, b = R.sources['/a'], L.sources['/a']
    assert (a.received, a.published, a.missing, a.next_index, a.episodes) == (b.received, b.published, b.missing, 71, 2)
    assert R.rejected['wrong_size'] == 1
    for k, v in L.agent.actor.state_dict().items():
        assert torch.equal(v, R.agent.actor.state_dict()[k])
    np.testing.assert_array_equal(R.buffer.obs[:61], L.buffer.obs[:61])
    # the same next batch and the same next update: the sampler RNG and optimiser state came back too
    torch.manual_seed(1)
    L.update()
    torch.manual_seed(1)
    R.update()
    for k, v in L.agent.critic1.state_dict().items():
        assert torch.equal(v, R.agent.critic1.state_dict()[k])
    # a learner for another env refuses the state instead of loading garbage
    other = load_config('td3', 'Hopper-v5', sets=['hidden=[16,16]', 'buffer_size=500'])
    with pytest.raises(Exception, match='InvertedPendulum'):
        OnlineLearner(other).restore(path)


def test_actor_checkpoint_is_the_offline_format(tmp_path):
    from policies.actor import load_actor
    from policies.checkpoint import load_manifest
    L = OnlineLearner(cfg())
    path = L.save_actor(str(tmp_path / 'actor-00000000'))
    m = load_manifest(path)
    assert m['algo'] == 'td3' and m['env_id'] == ENV_ID and 'replay.npz' not in m['files']
    assert m['action_spec']['joints'] == ['slider']  # the joint-level spec policy_node serves from
    a = load_actor(path).act(np.zeros(4))
    assert a.shape == (1,) and np.all(np.abs(a) <= 3.0)


def test_keep_newest_and_train_offline(tmp_path):
    for k, u in enumerate((0, 100, 200, 300, 50)):  # 50: a fresh run (resume:=false) in an old run_dir
        os.makedirs(tmp_path / ('actor-%08d' % u))
        os.utime(tmp_path / ('actor-%08d' % u), (1000 + k, 1000 + k))
    keep_newest(str(tmp_path), 'actor-', 2)
    assert sorted(os.listdir(tmp_path)) == ['actor-00000050', 'actor-00000300']
    data = [('/a', tr(i)) for i in range(50)] + [('/a', tr(50, obs_dim=2))]
    final = train_offline(cfg(), data, 30, str(tmp_path / 'run'), log=lambda *a: None)
    m = json.load(open(os.path.join(final, 'manifest.json')))
    assert m['updates'] == 30 and m['env_steps'] == 50
    assert os.path.exists(tmp_path / 'run' / 'learner' / 'replay.npz')
