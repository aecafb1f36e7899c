"""A3C: n-step returns and loss against their formulas; shared optimiser state; learns CartPole with 2 workers."""
import os

import numpy as np
import pytest
import torch

from policies.a3c import a3c_loss, load_policy, make_eval_env, nstep_returns, shared_optimizer, to_env_action
from policies.checkpoint import load_manifest
from policies.config import load_config
from policies.evaluate import evaluate
from policies.networks import build_network


def test_nstep_returns_bootstrap_and_terminal():
    r = nstep_returns([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], bootstrap=10.0, gamma=0.5)
    assert np.allclose(r, [1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 10, 2 + 0.5 * 3 + 0.25 * 10, 3 + 0.5 * 10])
    r = nstep_returns([1.0, 2.0], [0.0, 1.0], bootstrap=99.0, gamma=0.9)  # terminal: no bootstrap
    assert np.allclose(r, [1 + 0.9 * 2, 2])


def test_loss_matches_formula_categorical():
    torch.manual_seed(0)
    net = build_network({'type': 'actor_critic', 'body': 'mlp', 'in_dim': 3, 'hidden': [5], 'action': 'categorical',
                         'act_dim': 2})
    obs, act, ret = torch.randn(4, 3), torch.tensor([0, 1, 1, 0]), torch.tensor([1.0, -1.0, 0.5, 2.0])
    loss, parts = a3c_loss(net, obs, act, ret, value_coef=0.5, entropy_coef=0.01)
    logits, v = net(obs)
    logp_all = torch.log_softmax(logits, -1)
    logp = logp_all[torch.arange(4), act]
    ent = -(logp_all.exp() * logp_all).sum(-1)
    adv = ret - v
    want = -(logp * adv.detach()).mean() + 0.5 * (adv ** 2).mean() - 0.01 * ent.mean()
    assert torch.allclose(loss, want, atol=1e-6)
    assert torch.allclose(parts['entropy'], ent.mean())


def test_gaussian_head_and_action_mapping():
    net = build_network({'type': 'actor_critic', 'body': 'mlp', 'in_dim': 3, 'hidden': [5], 'action': 'gaussian',
                         'act_dim': 2, 'init_log_std': -1.0})
    mean, _ = net(torch.zeros(1, 3))
    d = net.distribution(mean)
    assert torch.allclose(d.stddev, torch.full((1, 2), float(np.exp(-1.0))))
    low, high = np.array([-2.0, 0.0]), np.array([2.0, 1.0])
    assert np.allclose(to_env_action(np.array([0.0, 1.0]), low, high), [0.0, 1.0])
    assert np.allclose(to_env_action(np.array([-5.0, -1.0]), low, high), [-2.0, 0.0])


@pytest.mark.parametrize('name', ['adam', 'rmsprop'])
def test_shared_optimizer_state_lives_in_shared_memory(name):
    net = build_network({'type': 'actor_critic', 'body': 'mlp', 'in_dim': 3, 'hidden': [4], 'action': 'categorical',
                         'act_dim': 2})
    opt = shared_optimizer(net.parameters(), {'optimizer': name, 'lr': 1e-3, 'adam_eps': 1e-8,
                                               'rmsprop_alpha': 0.99, 'rmsprop_eps': 0.1})
    for st in opt.state.values():
        assert all(v.is_shared() for v in st.values())
    before = [p.detach().clone() for p in net.parameters()]
    head, v = net(torch.randn(2, 3))
    (head.sum() + v.sum()).backward()
    opt.step()
    assert any(not torch.equal(a, b) for a, b in zip(before, net.parameters()))
    assert all(float(st['step']) == 1.0 for st in opt.state.values())
    # A step taken in another process moves this process's parameters and moments (shared, not copied).
    net.share_memory()
    after_one = [p.detach().clone() for p in net.parameters()]
    child = torch.multiprocessing.get_context('fork').Process(target=_step_once, args=(net, opt))
    child.start()
    child.join(60)
    assert child.exitcode == 0
    assert all(float(st['step']) == 2.0 for st in opt.state.values())
    assert any(not torch.equal(a, b) for a, b in zip(after_one, net.parameters()))


def _step_once(net, opt):
    head, v = net(torch.randn(2, 3))
    (head.sum() + v.sum()).backward()
    opt.step()


def test_a3c_learns_cartpole_two_workers(tmp_path):
    cfg = load_config('a3c', 'CartPole-v1', None, ['workers=2', 'seed=0'])
    cfg.update(run_dir=str(tmp_path / 'run'), resume=None, command='pytest', progress=False)
    from policies.a3c import train
    final = train(cfg)
    m = load_manifest(final)
    assert m['algo'] == 'a3c' and m['networks']['actor_critic']['action'] == 'categorical'
    # Re-evaluate the saved policy independently (deterministic: argmax of the logits).
    policy = load_policy(final)
    rets = evaluate(policy, make_eval_env(m), 5, seed=123)
    assert np.mean(rets) >= 400, rets
    assert os.path.exists(os.path.join(cfg['run_dir'], 'episodes.csv'))


def test_a3c_checkpoint_resumes(tmp_path):
    from policies.a3c import train
    from policies.checkpoint import load_checkpoint
    sets = ['workers=1', 'eval_every=0', 'stop_return=null', 'eval_episodes=1', 'checkpoint_every=1000']
    cfg = load_config('a3c', 'CartPole-v1', None, sets + ['total_steps=2000'])
    cfg.update(run_dir=str(tmp_path / 'a'), resume=None, command='pytest', progress=False)
    first = train(cfg)
    assert load_manifest(os.path.join(cfg['run_dir'], 'checkpoints', 'latest'))['env_steps'] >= 1000
    # one worker: each episode row's step is the env steps taken when it ended (the lengths so far), not the
    # count when the main process happened to read it
    from policies.logger import read_csv
    rows = read_csv(os.path.join(cfg['run_dir'], 'episodes.csv'))
    assert [int(r['step']) for r in rows] == list(np.cumsum([int(r['length']) for r in rows])), rows[:5]
    cfg2 = dict(cfg, total_steps=4000, resume=first, run_dir=str(tmp_path / 'b'))
    second = train(cfg2)
    m = load_manifest(second)
    assert m['env_steps'] >= 4000 and m['config']['optimizer'] == 'adam'
    a, _ = load_checkpoint(first)
    b, _ = load_checkpoint(second)
    assert set(a) == set(b) and any(not torch.equal(a[k], b[k]) for k in a)
