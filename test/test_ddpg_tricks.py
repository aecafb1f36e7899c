"""Each DDPG/TD3 trick flag checked against its definition on hand-made tensors and tiny networks."""
import copy

import numpy as np
import pytest
import torch

from policies.buffers import ReplayBuffer
from policies.config import load_config
from policies.ddpg import DDPG
from policies.schedules import linear_schedule
from policies.td_targets import hard_update, smoothed_action, soft_update, td_target


def test_td_target_single_and_twin():
    rew = torch.tensor([1.0, 0.5, -2.0])
    done = torch.tensor([0.0, 1.0, 0.0])
    q1 = torch.tensor([10.0, 3.0, 4.0])
    q2 = torch.tensor([8.0, 5.0, 6.0])
    gamma = 0.9
    assert torch.allclose(td_target(rew, done, gamma, q1), torch.tensor([1.0 + 0.9 * 10.0, 0.5, -2.0 + 0.9 * 4.0]))
    # clipped double-Q: min of the twins
    assert torch.allclose(td_target(rew, done, gamma, q1, q2), torch.tensor([1.0 + 0.9 * 8.0, 0.5, -2.0 + 0.9 * 4.0]))


def test_smoothing_noise_is_clipped_then_action_clipped():
    next_act = torch.tensor([[0.0, 0.9, -0.95]])
    noise = torch.tensor([[0.8, 0.3, -0.1]])
    out = smoothed_action(next_act, noise, noise_clip=torch.tensor(0.5), low=torch.tensor(-1.0),
                          high=torch.tensor(1.0))
    # 0 + clip(0.8 -> 0.5) = 0.5 ; 0.9 + 0.3 = 1.2 -> 1.0 ; -0.95 - 0.1 = -1.05 -> -1.0
    assert torch.allclose(out, torch.tensor([[0.5, 1.0, -1.0]]))


def test_soft_and_hard_update():
    src = torch.nn.Linear(3, 2)
    tgt = copy.deepcopy(src)
    with torch.no_grad():
        for p in tgt.parameters():
            p.fill_(1.0)
    before = [p.clone() for p in tgt.parameters()]
    soft_update(tgt, src, 0.1)
    for t, b, s in zip(tgt.parameters(), before, src.parameters()):
        assert torch.allclose(t, 0.9 * b + 0.1 * s)
    hard_update(tgt, src)
    for t, s in zip(tgt.parameters(), src.parameters()):
        assert torch.equal(t, s)


def test_linear_schedule():
    assert linear_schedule(0.4, 0.1, 100, 0) == 0.4
    assert linear_schedule(0.4, 0.1, 100, 50) == pytest.approx(0.25)
    assert linear_schedule(0.4, 0.1, 100, 1000) == pytest.approx(0.1)


# Each trick on both update paths: the readable autograd update and the fused one `fast_path: auto` picks.
PATHS = pytest.mark.parametrize('path', ['off', 'fp32'])


def _agent(algo, path, **over):
    sets = ['hidden=[16,16]', 'fast_path=%s' % path] + ['%s=%s' % kv for kv in over.items()]
    cfg = load_config(algo, 'InvertedPendulum-v5', sets=sets)
    torch.manual_seed(0)
    return DDPG(4, 1, np.array([-3.0]), np.array([3.0]), cfg), cfg


def _batch(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {'obs': torch.randn(n, 4, generator=g), 'act': torch.rand(n, 1, generator=g) * 6 - 3,
            'rew': torch.randn(n, generator=g), 'next_obs': torch.randn(n, 4, generator=g),
            'done': (torch.rand(n, generator=g) < 0.2).float()}


def _params(m):
    return [p.detach().clone() for p in m.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


@PATHS
def test_delayed_policy_updates_actor_every_d(path):
    agent, _ = _agent('td3', path, policy_delay=3)
    a0 = _params(agent.actor)
    c0 = _params(agent.critic1)
    agent.update(_batch(seed=1))
    assert not _same(c0, _params(agent.critic1)), 'critic must update every step'
    assert _same(a0, _params(agent.actor)), 'actor must not update on critic update 1 of 3'
    agent.update(_batch(seed=2))
    assert _same(a0, _params(agent.actor))
    agent.update(_batch(seed=3))
    assert not _same(a0, _params(agent.actor)), 'actor updates on critic update 3'
    assert agent.actor_updates == 1 and agent.critic_updates == 3


@PATHS
def test_hard_sync_every_c_and_not_before(path):
    agent, _ = _agent('ddpg', path, hard_sync_every=4, policy_delay=1)
    t0 = _params(agent.critic1_target)
    for i in range(3):
        agent.update(_batch(seed=i))
        assert _same(t0, _params(agent.critic1_target)), 'hard targets frozen between syncs'
    agent.update(_batch(seed=9))
    assert _same(_params(agent.critic1), _params(agent.critic1_target))
    assert _same(_params(agent.actor), _params(agent.actor_target))


@PATHS
def test_soft_sync_tau_each_actor_update(path):
    agent, cfg = _agent('td3', path, policy_delay=1, tau=0.25, target_sync='soft')  # the profile syncs hard
    t0 = _params(agent.critic1_target)
    agent.update(_batch(seed=4))
    for t, b, s in zip(agent.critic1_target.parameters(), t0, agent.critic1.parameters()):
        assert torch.allclose(t, 0.75 * b + 0.25 * s, atol=1e-7)


@PATHS
def test_update_target_matches_formula_with_twins_and_smoothing(path):
    """Recompute the TD target of one update by hand (same noise draw) and check the critic loss."""
    agent, cfg = _agent('td3', path, smoothing_noise=0.3, smoothing_clip=0.4)
    batch = _batch(seed=5)
    tgt_actor, c1t, c2t = (copy.deepcopy(m) for m in (agent.actor_target, agent.critic1_target, agent.critic2_target))
    c1, c2 = copy.deepcopy(agent.critic1), copy.deepcopy(agent.critic2)
    torch.manual_seed(123)
    agent.update(batch)
    torch.manual_seed(123)
    with torch.no_grad():
        a = tgt_actor(batch['next_obs'])
        noise = torch.randn_like(a) * 0.3 * 3.0       # sigma is relative to the half range (3)
        a = (a + noise.clamp(-0.4 * 3.0, 0.4 * 3.0)).clamp(-3.0, 3.0)
        y = batch['rew'] + 0.99 * (1 - batch['done']) * torch.min(c1t(batch['next_obs'], a), c2t(batch['next_obs'], a))
        want = ((c1(batch['obs'], batch['act']) - y) ** 2).mean() + ((c2(batch['obs'], batch['act']) - y) ** 2).mean()
    assert torch.allclose(agent.last['critic_loss'].detach(), want, rtol=1e-6)


@PATHS
def test_ddpg_without_twins_has_single_critic_and_weight_decay(path):
    agent, cfg = _agent('ddpg', path, critic_weight_decay=0.001)
    assert agent.critic2 is None
    assert agent.critic_opt.param_groups[0]['weight_decay'] == 0.001


def test_replay_buffer_wraps_and_samples_vectorised():
    b = ReplayBuffer(5, 2, 1, seed=0)
    for i in range(7):
        b.add(np.full(2, i), np.full(1, i), i, np.full(2, i + 1), i % 2)
    assert len(b) == 5 and b.pos == 2
    assert sorted(b.rew.tolist()) == [2, 3, 4, 5, 6]
    s = b.sample(64)
    assert s['obs'].shape == (64, 2) and s['obs'].dtype == torch.float32
    assert torch.equal(s['next_obs'][:, 0], s['obs'][:, 0] + 1)


def test_replay_buffer_resumes_into_a_larger_capacity_oldest_first(tmp_path):
    """A run resumed with more total_steps gets a larger buffer (capacity = min(buffer_size, total_steps))."""
    small = ReplayBuffer(5, 2, 1, seed=0)
    for i in range(7):  # wrapped: holds 2..6, next write at 2
        small.add(np.full(2, i), np.full(1, i), i, np.full(2, i + 1), 0)
    small.save(tmp_path / 'full.npz')
    big = ReplayBuffer(8, 2, 1, seed=0)
    big.load(tmp_path / 'full.npz')
    assert (len(big), big.pos) == (5, 5) and big.rew[:5].tolist() == [2, 3, 4, 5, 6]
    big.add(np.full(2, 7), np.full(1, 7), 7, np.full(2, 8), 0)       # goes on after the newest
    assert big.rew[:6].tolist() == [2, 3, 4, 5, 6, 7]
    s = big.sample(64)
    assert torch.equal(s['next_obs'][:, 0], s['obs'][:, 0] + 1) and set(s['rew'].tolist()) <= {2, 3, 4, 5, 6, 7}
    part = ReplayBuffer(5, 2, 1, seed=0)
    for i in range(3):  # not full: copied as is
        part.add(np.full(2, i), np.full(1, i), i, np.full(2, i + 1), 0)
    part.save(tmp_path / 'part.npz')
    big = ReplayBuffer(8, 2, 1, seed=0)
    big.load(tmp_path / 'part.npz')
    assert (len(big), big.pos) == (3, 3) and big.rew[:3].tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match='would drop'):
        ReplayBuffer(4, 2, 1).load(tmp_path / 'full.npz')
    small = ReplayBuffer(4, 2, 1, seed=0)  # a larger saved buffer whose transitions fit
    small.load(tmp_path / 'part.npz')
    assert (len(small), small.pos) == (3, 3) and small.rew[:3].tolist() == [0, 1, 2]
    exact = ReplayBuffer(5, 2, 1, seed=0)  # the buffer that exactly fits them: (5 % 5) = next write at 0
    exact.load(tmp_path / 'full.npz')
    assert (len(exact), exact.pos) == (5, 2)  # same capacity: the ring as it was
