"""TD7's components against their formulas, its config, its served policy, and a resume that is exact."""
import dataclasses
import json
import math
import os

import numpy as np
import pytest
import torch

from policies import td7
from policies.actor import DeterministicActor, load_actor
from policies.config import ConfigError, check_config, load_config
from policies.envs import make_env
from policies.evaluate import evaluate
from policies.lap import LAPReplay, SumTree, lap_huber, lap_priority
from policies.sale import TD7Policy, TwinCritic, avg_l1_norm


def test_avg_l1_norm_divides_by_the_mean_absolute_value():
    x = torch.tensor([[1.0, -3.0, 2.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    out = avg_l1_norm(x)
    assert torch.allclose(out[0], x[0] / 2.0)
    assert torch.equal(out[1], x[1])          # the eps floor: zeros stay zeros, no NaN
    assert torch.allclose(out[0].abs().mean(), torch.tensor(1.0))


def test_lap_priority_and_huber_match_a_direct_computation():
    td = torch.tensor([[0.2, 0.5], [3.0, 1.5], [0.9, 2.0]])
    alpha, floor = 0.4, 1.0
    want_p = [max(max(row), floor) ** alpha for row in td.tolist()]
    assert np.allclose(lap_priority(td, floor, alpha).numpy(), want_p)
    per = [sum(0.5 * x * x if x < floor else floor * x for x in row) for row in td.tolist()]
    assert math.isclose(float(lap_huber(td, floor)), sum(per) / len(per), rel_tol=1e-6)


def test_sum_tree_draws_follow_the_priorities():
    rng = np.random.default_rng(3)
    tree = SumTree(10)
    p = np.array([1.0, 0.0, 3.0, 0.5, 0.5, 2.0, 0.0, 1.0, 4.0, 0.0])
    tree.set(np.arange(10), p)
    assert math.isclose(tree.total, p.sum())
    draws = tree.find(rng.random(200_000) * tree.total)
    freq = np.bincount(draws, minlength=10) / len(draws)
    assert np.all(freq[p == 0] == 0)
    # binomial standard error at n = 200k is below 0.0011 for every cell; 5 sigma
    assert np.max(np.abs(freq - p / p.sum())) < 0.0055, freq
    # a write refreshes every ancestor; a rebuild from the leaves gives the same tree
    tree.set([2, 2, 7], [0.0, 6.0, 0.25])
    other = SumTree(10)
    other.load_leaves(tree.leaves())
    assert np.array_equal(tree.nodes, other.nodes) and math.isclose(tree.total, 14.25)


def test_lap_replay_new_entries_take_the_max_priority_and_it_resets():
    buf = LAPReplay(8, 2, 1, seed=0)
    for i in range(4):
        buf.add([i, i], [0.0], 0.0, [i, i], False)
    buf.sample(4)
    buf.update_priority(torch.tensor([5.0, 2.0, 1.0, 1.0]))
    assert buf.max_priority == 5.0
    buf.add([9, 9], [0.0], 0.0, [9, 9], False)
    assert buf.tree.leaves(5)[4] == 5.0
    buf.last_indices = np.arange(5)
    buf.update_priority(np.array([1.0, 1.5, 1.0, 1.0, 1.0]))
    buf.reset_max_priority()
    assert buf.max_priority == 1.5


def test_lap_replay_saves_and_restores_its_priorities(tmp_path):
    buf = LAPReplay(16, 3, 2, seed=1)
    rng = np.random.default_rng(0)
    for _ in range(20):   # wraps
        buf.add(rng.normal(size=3), rng.normal(size=2), 1.0, rng.normal(size=3), False)
        buf.sample(4)
        buf.update_priority(rng.uniform(1, 3, 4))
    path = str(tmp_path / 'r.npz')
    buf.save(path)
    other = LAPReplay(16, 3, 2, seed=99)
    other.load(path)
    assert np.array_equal(other.tree.nodes, buf.tree.nodes) and other.max_priority == buf.max_priority
    assert np.array_equal(other.sample_indices(64), buf.sample_indices(64))


@pytest.mark.parametrize('path', ['off', 'fp32'])   # the readable update and the fused one auto picks
def test_value_clipping_bounds_the_bootstrapped_value(path):
    hp = check_config(td7.TD7Config, {'zs_dim': 8, 'enc_hidden': 8, 'actor_hidden': 8, 'critic_hidden': 8,
                                      'batch_size': 16, 'target_update_every': 1000, 'fast_path': path})
    agent = td7.TD7(3, 1, np.array([-1.0]), np.array([1.0]), hp)
    with torch.no_grad():   # a target critic that says 1000 everywhere
        for b in agent.critic_target.biases:
            b.zero_()
        for w in agent.critic_target.weights:
            w.zero_()
        agent.critic_target.biases[3].fill_(1000.0)
    buf = LAPReplay(64, 3, 1, seed=0)
    for _ in range(32):
        buf.add(np.zeros(3), [0.0], 1.0, np.zeros(3), False)
    agent.q_low, agent.q_high = -5.0, 7.0
    agent.train_step(buf)
    # y = r + gamma * clip(1000, -5, 7) = 1 + 0.99 * 7 for every sample
    assert math.isclose(agent.seen_high, 1 + 0.99 * 7, rel_tol=1e-6)
    assert math.isclose(agent.seen_low, 1 + 0.99 * 7, rel_tol=1e-6)
    agent.hp = dataclasses.replace(hp, value_clipping=False)
    agent.train_step(buf)
    assert agent.seen_high > 900


def test_checkpoint_rule_on_a_scripted_sequence_of_returns():
    rule = td7.CheckpointRule(episodes_after_switch=3, switch_updates=100, reset_weight=0.9)
    # one episode per assessment before the switch: every episode either becomes the checkpoint or is dropped
    assert rule.episode_end(50, 10.0) == (True, 50)        # anything beats -inf
    assert rule.episode_end(40, 5.0) == (False, 40)         # below the bar 10: dropped, trained on anyway
    assert rule.episode_end(30, 12.0) == (True, 30)         # new bar 12
    for u in range(0, 101):
        rule.before_update(u)
    assert rule.episodes == 3 and math.isclose(rule.best_min_return, 12.0 * 0.9)
    assert rule.episode_end(10, 20.0) == (False, 0)         # still assessing (1 of 3)
    assert rule.episode_end(10, 11.0) == (False, 0)         # min 11 >= 10.8: go on
    assert rule.episode_end(10, 15.0) == (True, 30)         # survived three: checkpoint, bar = min = 11
    assert rule.best_min_return == 11.0
    assert rule.episode_end(10, 30.0) == (False, 0)
    assert rule.episode_end(20, 9.0) == (False, 30)         # min 9 < 11: assessment ends early, not kept
    assert rule.assessed_episodes == 0 and rule.min_return == math.inf
    # switch at 0 updates: the first assessment already takes all its episodes, and its minimum is the bar
    rule = td7.CheckpointRule(episodes_after_switch=3, switch_updates=0, reset_weight=0.9)
    assert rule.episode_end(10, 20.0) == (False, 0) and rule.episode_end(10, 7.0) == (False, 0)
    assert rule.episode_end(10, 15.0) == (True, 30) and rule.best_min_return == 7.0
    rule.before_update(0)
    assert rule.episodes == 3 and math.isclose(rule.best_min_return, 7.0 * 0.9)


def test_td7_config_is_typed_and_written_once():
    cfg = load_config('td7', 'Hopper-v5')
    assert cfg['batch_size'] == 256 and cfg['target_update_every'] == 250 and cfg['learning_starts'] == 25000
    assert cfg['exploration_noise'] == 0.1 and cfg['target_noise'] == 0.2 and cfg['target_noise_clip'] == 0.5
    assert cfg['sale'] and cfg['lap'] and cfg['value_clipping'] and cfg['policy_checkpoints']
    assert load_config('td7', 'Hopper-v5', sets=['buffer_size=1e5'])['buffer_size'] == 100000
    with pytest.raises(ConfigError, match='unknown config key'):
        load_config('td7', 'Hopper-v5', sets=['batchsize=64'])
    with pytest.raises(ConfigError, match='sale must be bool'):
        load_config('td7', 'Hopper-v5', sets=['sale=maybe'])
    with pytest.raises(ConfigError, match='batch_size must be int'):
        load_config('td7', 'Hopper-v5', sets=['batch_size=2.5'])
    for f in dataclasses.fields(td7.TD7Config):
        assert f.metadata.get('doc'), f.name


def test_twin_critic_equals_two_separate_critics():
    torch.manual_seed(0)
    critic = TwinCritic(5, 2, zs_dim=4, hidden=8)
    obs, act, zsa, zs = torch.randn(6, 5), torch.randn(6, 2), torch.randn(6, 4), torch.randn(6, 4)
    out = critic(obs, act, zsa, zs)
    w, b = critic.weights, critic.biases
    for k in range(2):
        h = avg_l1_norm(torch.cat([obs, act], 1) @ w[0][k] + b[0][k])
        h = torch.cat([h, zsa, zs], 1)
        h = torch.nn.functional.elu(h @ w[1][k] + b[1][k])
        h = torch.nn.functional.elu(h @ w[2][k] + b[2][k])
        assert torch.allclose(out[:, k], (h @ w[3][k] + b[3][k]).squeeze(1), atol=1e-5)


@pytest.mark.parametrize('zs_dim', [16, 0])
def test_served_numpy_forward_matches_the_torch_module(zs_dim):
    torch.manual_seed(1)
    policy = TD7Policy(7, 3, zs_dim=zs_dim, enc_hidden=32, hidden=32, action_low=[-1, -2, 0], action_high=[1, 2, 4])
    served = DeterministicActor(policy)
    assert served.td7_plan is not None
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = rng.normal(size=7) * 3
        with torch.no_grad():
            want = policy(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()
        assert np.allclose(served.act(obs), want, atol=1e-5)


def _tiny_cfg(run_dir, env_id='InvertedPendulum-v5', **over):
    cfg = load_config('td7', env_id, sets=[
        'total_steps=1100', 'learning_starts=300', 'zs_dim=16', 'enc_hidden=16', 'actor_hidden=16',
        'critic_hidden=16', 'batch_size=32', 'eval_every=500', 'eval_episodes=2', 'checkpoint_every=300',
        'target_update_every=50', 'tensorboard=false', 'progress=false'])
    cfg.update(run_dir=run_dir, **over)
    return cfg


@pytest.mark.parametrize('checkpoints', [True, False])
def test_resume_continues_as_if_never_stopped(tmp_path, checkpoints, capsys):
    """Encoders, sum-tree, clipping range, checkpoint policy and its counters all come back."""
    full = td7.train(_tiny_cfg(str(tmp_path / 'full'), policy_checkpoints=checkpoints))
    paused = td7.train(_tiny_cfg(str(tmp_path / 'split'), policy_checkpoints=checkpoints, pause_at=650))
    assert os.path.basename(paused) == 'latest'
    done = json.load(open(os.path.join(paused, 'manifest.json')))['env_steps']   # before the resume rewrites it
    capsys.readouterr()
    resumed = td7.train(_tiny_cfg(str(tmp_path / 'split'), policy_checkpoints=checkpoints, resume=paused))
    total = json.load(open(os.path.join(resumed, 'manifest.json')))['env_steps']
    assert ' %d steps in ' % (total - done) in capsys.readouterr().out   # this process's steps
    a, b = load_actor(full), load_actor(resumed)
    obs = np.linspace(-0.5, 0.5, 4)
    assert np.array_equal(a.act(obs), b.act(obs))
    ma, mb = (json.load(open(os.path.join(p, 'manifest.json'))) for p in (full, resumed))
    assert ma['updates'] == mb['updates'] > 0 and ma['eval'] == mb['eval']
    from safetensors.torch import load_file
    wa, wb = (load_file(os.path.join(p, 'weights.safetensors')) for p in (full, resumed))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    sa, sb = (json.load(open(os.path.join(p, 'train_state.json'))) for p in (full, resumed))
    assert sa['agent'] == sb['agent'] and sa['checkpoint_rule'] == sb['checkpoint_rule']


@pytest.mark.parametrize('checkpoints', [False, True])
def test_live_policy_is_the_actor_on_the_fixed_encoder(tmp_path, checkpoints):
    final = td7.train(_tiny_cfg(str(tmp_path / 'run'), policy_checkpoints=checkpoints))
    live = td7.save_live_policy(final, str(tmp_path / 'live'))
    from safetensors.torch import load_file
    src, out = (load_file(os.path.join(p, 'weights.safetensors')) for p in (final, live))
    assert all(torch.equal(out['policy.' + k], v) for k, v in src.items() if k.startswith('actor.'))
    assert all(torch.equal(out['policy.encoder.' + k[len('fixed_encoder.state.'):]], v)
               for k, v in src.items() if k.startswith('fixed_encoder.state.'))
    manifest = json.load(open(os.path.join(live, 'manifest.json')))
    assert manifest['resumable'] is False and manifest['eval'] is None
    served, acting = load_actor(final), load_actor(live)
    obs = np.linspace(-0.5, 0.5, 4)
    if not checkpoints:   # the run serves its live policy: the copy is that policy, byte for byte
        assert np.array_equal(served.act(obs), acting.act(obs))
    with pytest.raises(td7.ckpt.CheckpointError, match='resumable TD7 checkpoint'):
        td7.save_live_policy(live, str(tmp_path / 'again'))


def test_final_evaluation_measures_the_policy_it_saves(tmp_path, monkeypatch):
    """Fixed-length episodes ending on an evaluation step: the checkpoint made at the last episode end, after
    that step's evaluation, is evaluated again for the final manifest (not reported with the one before it)."""
    monkeypatch.setattr(td7.CheckpointRule, 'episode_end', lambda self, length, ret: (True, length))
    cfg = _tiny_cfg(str(tmp_path / 'run'), env_id='Pendulum-v1', total_steps=1000, learning_starts=200)
    final = td7.train(cfg)
    manifest = json.load(open(os.path.join(final, 'manifest.json')))
    rets = evaluate(load_actor(final), make_env('Pendulum-v1'), 2, seed=cfg['seed'] + 10_000)
    assert manifest['eval']['step'] == 1000 and manifest['eval']['mean'] == float(np.mean(rets))
