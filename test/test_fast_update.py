"""The fast update path (policies/fast_update.py) computes the plain path's update.

Tolerances: fast_path=fp32 differs from the plain autograd update only in summation order (rtol 1e-5);
fast_path=bf16 multiplies the hidden->hidden layers in bf16 (8-bit mantissa, fp32 accumulation) while the
first/last layers, Q values and TD targets stay fp32: losses and Q values within 1e-2 relative (measured
<= 3e-3 at 128-96 units), gradients within 1e-1 relative in Frobenius norm (measured <= 3.5e-2, the first
layer's; deeper layers ~1e-2) -- far below minibatch gradient noise, and 10x+ above what a wrong mask,
transpose or missing term gives (~1)."""
import copy
import json
import os

import numpy as np
import pytest
import torch

from policies import ddpg
from policies.actor import load_actor
from policies.checkpoint import load_checkpoint
from policies.config import load_config
from policies.cpu import cpu_has_fast_bf16
from policies.ddpg import DDPG, resolve_fast_path

TOL = {'fp32': dict(loss=1e-5, grad=1e-5), 'bf16': dict(loss=1e-2, grad=1e-1)}
OBS, ACT = 11, 3


def _agent(algo, fast_path, **over):
    sets = ['hidden=[128,96]', 'fast_path=%s' % fast_path] + ['%s=%s' % kv for kv in over.items()]
    cfg = load_config(algo, 'Hopper-v5', sets=sets)
    torch.manual_seed(0)
    return DDPG(OBS, ACT, -np.ones(ACT), np.ones(ACT), cfg)


def _batch(n=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {'obs': torch.randn(n, OBS, generator=g), 'act': torch.rand(n, ACT, generator=g) * 2 - 1,
            'rew': torch.randn(n, generator=g) * 2 + 3, 'next_obs': torch.randn(n, OBS, generator=g),
            'done': (torch.rand(n, generator=g) < 0.1).float()}


def _rel(a, b):
    return float((a - b).norm() / b.norm().clamp_min(1e-12))


class _Nets:
    """Copies of an agent's networks as they are before an update."""

    def __init__(self, agent):
        for name in ('actor_target', 'critic1', 'critic2', 'critic1_target', 'critic2_target'):
            net = getattr(agent, name)
            setattr(self, name, copy.deepcopy(net) if net is not None else None)


def _hand_loss(agent_before, batch, cfg, noise_seed):
    """The TD target and critic loss by hand from copies of the nets, with the update's noise draw."""
    torch.manual_seed(noise_seed)
    with torch.no_grad():
        a = agent_before.actor_target(batch['next_obs'])
        if cfg['target_smoothing']:
            noise = torch.randn_like(a) * cfg['smoothing_noise']
            c = cfg['smoothing_clip']
            a = (a + noise.clamp(-c, c)).clamp(-1.0, 1.0)
        q_next = agent_before.critic1_target(batch['next_obs'], a)
        if agent_before.critic2 is not None:
            q_next = torch.min(q_next, agent_before.critic2_target(batch['next_obs'], a))
        y = batch['rew'] + cfg['gamma'] * (1 - batch['done']) * q_next
    loss = ((agent_before.critic1(batch['obs'], batch['act']) - y) ** 2).mean()
    if agent_before.critic2 is not None:
        loss = loss + ((agent_before.critic2(batch['obs'], batch['act']) - y) ** 2).mean()
    loss.backward()   # the critic-loss gradient alone (the plain path's critic1.grad also gets the actor loss's)
    return y, loss.detach(), [p.grad for p in agent_before.critic1.parameters()]


@pytest.mark.parametrize('precision', ['fp32', 'bf16'])
@pytest.mark.parametrize('algo,over', [('td3', {}), ('ddpg', {'critic_weight_decay': 1e-3, 'hard_sync_every': 2}),
                                       ('td3', {'actor_anchor': 0.4, 'actor_anchor_updates': 3})])
def test_fast_path_matches_plain_targets_losses_grads(precision, algo, over):
    plain, fast = _agent(algo, 'off', **over), _agent(algo, precision, **over)
    assert fast.fast is not None and plain.fast is None
    for p, q in zip(plain.tensors().values(), fast.tensors().values()):
        assert torch.equal(p, q)                                       # same initial weights
    tol = TOL[precision]
    for i in range(4):
        batch = _batch(seed=i)
        before = _Nets(plain)
        y, want, critic_grads = _hand_loss(before, batch, plain.cfg, 100 + i)
        for agent in (plain, fast):
            torch.manual_seed(100 + i)
            agent.update(batch)
        # same TD targets and losses as the formula and as the plain path
        assert _rel(plain.last['critic_loss'].detach(), want) < 1e-5
        assert _rel(fast.last['critic_loss'], want) < tol['loss'], (i, precision)
        assert _rel(fast.last['q1'], plain.last['q1'].detach()) < tol['loss']
        for g, q in zip(critic_grads, fast.critic1.parameters()):
            assert _rel(q.grad, g) < tol['grad'], (precision, 'critic', q.shape)
        if 'actor_loss' in plain.last:
            assert _rel(fast.last['actor_loss'], plain.last['actor_loss'].detach()) < tol['loss']
            for p, q in zip(plain.actor.parameters(), fast.actor.parameters()):
                assert _rel(q.grad, p.grad) < tol['grad'], (precision, 'actor', p.shape)
        # everything is kept in step: counters, and targets still equal their sources after a hard sync
        assert (fast.critic_updates, fast.actor_updates) == (plain.critic_updates, plain.actor_updates)
        if plain.cfg['target_sync'] == 'hard' and plain.critic_updates % plain.cfg['hard_sync_every'] == 0:
            for p, q in zip(fast.critic1.parameters(), fast.critic1_target.parameters()):
                assert torch.equal(p, q)
        # and parameters stay fp32 masters close to the plain path's
        for p, q in zip(plain.tensors().values(), fast.tensors().values()):
            assert q.dtype == torch.float32
            assert float((p - q).abs().max()) < (1e-5 if precision == 'fp32' else 1e-2)


def test_fast_fp32_soft_sync_is_the_plain_formula():
    agent = _agent('td3', 'fp32', policy_delay=1, tau=0.25, target_sync='soft')
    t0 = [p.detach().clone() for p in agent.critic2_target.parameters()]
    agent.update(_batch(seed=7))
    for t, b, s in zip(agent.critic2_target.parameters(), t0, agent.critic2.parameters()):
        assert torch.allclose(t, 0.75 * b + 0.25 * s, atol=1e-7)


def test_auto_resolution():
    assert resolve_fast_path('auto', [400, 300]) == ('bf16' if cpu_has_fast_bf16() else 'fp32')
    assert resolve_fast_path('auto', [16, 16]) == 'fp32'         # small nets: bf16 would not pay
    assert resolve_fast_path(False, [400, 300]) == 'off'        # YAML reads a bare `off` as false
    assert resolve_fast_path('fp32', [16, 16]) == 'fp32'
    with pytest.raises(ValueError, match='fast_path'):
        resolve_fast_path('fp16', [400, 300])


def _cfg(tmp, name, total, fast_path, resume=None, pause_at=0):
    cfg = load_config('td3', 'InvertedPendulum-v5', sets=[
        'hidden=[128,128]', 'learning_starts=300', 'batch_size=32', 'eval_every=100000', 'eval_episodes=2',
        'checkpoint_every=100000', 'tensorboard=false', 'log_every=100', 'fast_path=%s' % fast_path,
        'pause_at=%d' % pause_at])
    cfg.update(total_steps=total, run_dir=os.path.join(tmp, name), resume=resume, progress=False, command='test')
    return cfg


def test_fast_path_pause_and_exact_resume_and_fp32_served_actor(tmp_path):
    tmp = str(tmp_path)
    final_a = ddpg.train(_cfg(tmp, 'a', 1000, 'bf16'))
    latest = ddpg.train(_cfg(tmp, 'b', 1000, 'bf16', pause_at=500))
    m = json.load(open(os.path.join(latest, 'manifest.json')))
    assert 500 <= m['env_steps'] < 1000 and not os.path.exists(os.path.join(tmp, 'b', 'final'))
    final_b = ddpg.train(_cfg(tmp, 'b', 1000, 'bf16', resume=latest))
    ta, ma = load_checkpoint(final_a)
    tb, mb = load_checkpoint(final_b)
    assert ma['updates'] == mb['updates'] == 700 and ma['env_steps'] == mb['env_steps'] == 1000
    assert set(ta) == set(tb)
    for k in ta:
        assert ta[k].dtype == torch.float32, k                     # actor (and everything) saved fp32
        assert torch.equal(ta[k], tb[k]), k
    assert ma['eval']['mean'] == mb['eval']['mean']
    assert ma['config']['fast_path'] == 'bf16'
    # The served actor is the fp32 network: same actions as a plain fp32 Actor built from the saved weights.
    actor = load_actor(final_a)
    obs = np.linspace(-0.5, 0.5, 4)
    from policies.networks import Actor
    ref = Actor(4, 1, [128, 128], [-3.0], [3.0])
    ref.load_state_dict({k[len('actor.'):]: v for k, v in ta.items() if k.startswith('actor.')})
    from policies.actor import DeterministicActor
    assert actor.act(obs).tobytes() == DeterministicActor(ref).act(obs).tobytes()   # the same serving forward


def _copies_current(stack):
    bf = torch.bfloat16
    return all(torch.equal(stack.W16[l], stack.W[l].to(bf)) and torch.equal(stack.b16[l], stack.b[l].to(bf))
               for l in stack.low)


def test_bf16_copies_follow_the_masters_through_steps_syncs_and_loads():
    """The bf16 copies are re-derived only when the masters changed: every copy not marked stale must equal
    its master, after critic steps, actor steps, soft syncs and a checkpoint load."""
    agent = _agent('td3', 'bf16')
    torch.manual_seed(1)
    other = DDPG(OBS, ACT, -np.ones(ACT), np.ones(ACT), agent.cfg)   # different weights to load
    fast = agent.fast
    stacks = {'actor': fast.actor, 'critic': fast.critic, 'actor_t': fast.actor_t, 'critic_t': fast.critic_t}
    assert all(s.low for s in stacks.values())
    for i in range(5):
        agent.update(_batch(seed=i))
        for name, s in stacks.items():
            assert s.stale or _copies_current(s), (i, name)
        # and nothing is re-derived needlessly: after an actor step (every 2nd update with policy_delay 2) the
        # critic was refreshed for Q1 and the targets were just synced; after a critic-only step the reverse
        even = agent.critic_updates % 2 == 0
        assert (fast.critic.stale, fast.actor_t.stale, fast.critic_t.stale) == (not even, even, even)
    for s in stacks.values():
        s.refresh()
        assert _copies_current(s) and not s.stale
    agent.load_tensors(other.tensors(), 'test')
    for name, s in stacks.items():
        assert s.stale or _copies_current(s), ('after load', name)
    # and the update after the load reads the loaded weights: its TD target is the one of `other`'s nets
    before = _Nets(other)
    y, want, _ = _hand_loss(before, _batch(seed=9), agent.cfg, 109)
    torch.manual_seed(109)
    agent.update(_batch(seed=9))
    assert _rel(agent.last['critic_loss'], want) < TOL['bf16']['loss']
