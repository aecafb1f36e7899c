"""init_from: a new run starts from another checkpoint's networks (fine-tuning), with everything else fresh."""
import json
import os
import shutil

import numpy as np
import pytest
import torch

from policies import ddpg
from policies.actor import DeterministicActor
from policies.checkpoint import CheckpointError, load_checkpoint, load_manifest
from policies.config import ConfigError, load_config


def _cfg(tmp, name, total, **sets):
    cfg = load_config('td3', 'InvertedPendulum-v5', sets=[
        'hidden=[32,32]', 'learning_starts=300', 'batch_size=32', 'eval_every=100000', 'eval_episodes=2',
        'checkpoint_every=100000', 'tensorboard=false', 'log_every=100'])
    cfg.update(total_steps=total, run_dir=os.path.join(tmp, name), progress=False, command='test', **sets)
    return cfg


def test_a_run_started_from_a_checkpoint_acts_with_its_networks_and_nothing_else(tmp_path):
    tmp = str(tmp_path)
    source = ddpg.train(_cfg(tmp, 'source', 700))
    # 300 steps = learning_starts: no update yet, so the networks are the source's exactly
    started = ddpg.train(_cfg(tmp, 'started', 300, init_from=source))
    ts, _ = load_checkpoint(source)
    tn, mn = load_checkpoint(started)
    assert set(ts) == set(tn)
    for k in ts:
        assert torch.equal(ts[k], tn[k]), k
    assert mn['updates'] == 0 and mn['env_steps'] == 300 and mn['config']['init_from'] == source
    # its first steps were the source actor's actions with exploration noise (0.1 of the half range), not the
    # uniform random ones a fresh run takes
    with np.load(os.path.join(started, 'replay.npz'), allow_pickle=False) as z:
        obs, act, n = z['obs'], z['act'], int(z['meta'][1])
    with torch.inference_mode():
        agent_actions = DeterministicActor.from_checkpoint(started).network(torch.from_numpy(obs[:n]).float()).numpy()
    half_range = 3.0
    assert np.std(act[:n] - agent_actions) < 0.15 * half_range, np.std(act[:n] - agent_actions)


def test_init_from_refuses_what_it_cannot_start_from(tmp_path):
    """An actor-only checkpoint, another critic count, another env, a missing path, more past observations or
    commands than the run reads, another hidden width."""
    tmp = str(tmp_path)
    source = ddpg.train(_cfg(tmp, 'source', 400))
    best = os.path.join(tmp, 'source', 'best')
    assert 'critic1' not in load_manifest(best)['networks']
    with pytest.raises(CheckpointError, match='actor only'):
        ddpg.train(_cfg(tmp, 'b', 300, init_from=best))
    with pytest.raises(CheckpointError, match='two critics, this run twin_critics=False'):
        ddpg.train(_cfg(tmp, 'd', 300, init_from=source, twin_critics=False))
    other_env = load_config('td3', 'InvertedDoublePendulum-v5', sets=['hidden=[32,32]', 'tensorboard=false'])
    other_env.update(total_steps=300, run_dir=os.path.join(tmp, 'e'), progress=False, init_from=source)
    with pytest.raises(CheckpointError, match='trained on InvertedPendulum-v5, this run is on InvertedDoublePendulum'):
        ddpg.train(other_env)
    with pytest.raises(CheckpointError, match='init_from .*absent.* does not exist'):
        ddpg.train(_cfg(tmp, 'f', 300, init_from=os.path.join(tmp, 'absent')))
    seeing = ddpg.train(_cfg(tmp, 'seeing', 300, observation_history=1))
    with pytest.raises(CheckpointError, match='reads 1 past observations, this run only 0'):
        ddpg.train(_cfg(tmp, 'g', 300, init_from=seeing))
    with pytest.raises(CheckpointError, match='reads 1 past commands, this run only 0'):
        ddpg.train(_cfg(tmp, 'c', 300, init_from=ddpg.train(_cfg(tmp, 'remembering', 300, action_history=1))))
    with pytest.raises(CheckpointError, match=r'init_from .*actor.net.0.bias has shape \[32\], network expects \[16\]'):
        ddpg.train(_cfg(tmp, 'h', 300, init_from=source, hidden=[16, 16]))


@pytest.mark.parametrize('path', ['off', 'fp32'])
def test_an_actor_only_start_trains_fresh_critics_first_and_holds_the_actor_through_the_warmup(tmp_path, path):
    """From a best (actor-only) checkpoint, widened to read a past command: the actor and its target are the
    source's, the critics fresh; for critic_warmup updates only the critics and their soft targets move."""
    tmp = str(tmp_path)
    ddpg.train(_cfg(tmp, 'source', 700))
    best = os.path.join(tmp, 'source', 'best')
    with pytest.raises(CheckpointError, match='actor only.*or critic_warmup > 0'):
        ddpg.train(_cfg(tmp, 'refused', 300, init_from=best))
    sets = dict(init_from=best, critic_warmup=1000, action_history=1, fast_path=path)
    fresh = ddpg.train(_cfg(tmp, 'fresh', 300, **sets))            # = learning_starts: no update yet
    held = ddpg.train(_cfg(tmp, 'held', 500, **sets))              # 200 critic updates, all in the warm-up
    ts, _ = load_checkpoint(best)
    tf, _ = load_checkpoint(fresh)
    th, mh = load_checkpoint(held)
    w0 = ts['actor.net.0.weight']
    for name in ('actor', 'actor_target'):
        assert torch.equal(tf[name + '.net.0.weight'][:, :4], w0), name
        assert not tf[name + '.net.0.weight'][:, 4:].any(), name       # the new input starts at zero weight
    assert all(torch.equal(th[k], tf[k]) for k in th if k.startswith('actor.'))
    for k in (k for k in th if k.startswith('actor_target.')):      # soft-synced onto the same actor: rounding
        torch.testing.assert_close(th[k], tf[k], rtol=0, atol=1e-6)
    critic_keys = [k for k in th if k.startswith('critic')]
    assert critic_keys and all(not torch.equal(th[k], tf[k]) for k in critic_keys if k.endswith('.weight'))
    state = json.loads(open(os.path.join(held, 'train_state.json')).read())
    assert mh['updates'] == state['critic_updates'] == 200 and state['actor_updates'] == 0
    # past the warm-up the actor learns as usual
    moved = ddpg.train(_cfg(tmp, 'moved', 500, **dict(sets, critic_warmup=100)))
    assert json.loads(open(os.path.join(moved, 'train_state.json')).read())['actor_updates'] == 50
    assert not torch.equal(load_checkpoint(moved)[0]['actor.net.2.weight'], tf['actor.net.2.weight'])


def test_an_anchored_fine_tune_stays_nearer_its_start_and_resumes_with_its_anchor(tmp_path):
    """actor_anchor: the starting actor rides in the checkpoint (a resume continues anchored to it), and the
    same updates move the actor less from it than without the anchor; refused without init_from."""
    tmp = str(tmp_path)
    ddpg.train(_cfg(tmp, 'source', 700))
    best = os.path.join(tmp, 'source', 'best')
    start = load_checkpoint(best)[0]
    moved = {}
    for beta in (0.0, 50.0):
        sets = dict(init_from=best, critic_warmup=100, actor_anchor=beta)
        paused = ddpg.train(_cfg(tmp, 'paused%g' % beta, 900, pause_at=600, **sets))
        resumed = ddpg.train(_cfg(tmp, 'paused%g' % beta, 900, resume=paused, **sets))
        whole = ddpg.train(_cfg(tmp, 'whole%g' % beta, 900, **sets))
        tr, tw = load_checkpoint(resumed)[0], load_checkpoint(whole)[0]
        assert set(tr) == set(tw) and all(torch.equal(tr[k], tw[k]) for k in tr)      # the resume is exact
        assert ('actor_anchor.net.0.weight' in tw) == (beta > 0)
        if beta:
            assert all(torch.equal(tw['actor_anchor.' + k[6:]], start[k]) for k in start if k.startswith('actor.'))
        moved[beta] = sum(float((tw[k] - start[k]).square().sum()) for k in start if k.startswith('actor.net'))
    assert moved[50.0] < 0.5 * moved[0.0], moved
    # a falling anchor: beta, beta / 2, then 0 from the second actor update on
    agent = ddpg.DDPG(4, 1, np.array([-3.0]), np.array([3.0]), _cfg(tmp, 'x', 1, actor_anchor=0.4,
                                                                  actor_anchor_updates=2))
    weights = []
    for agent.actor_updates in range(4):
        weights.append(agent.anchor_weight())
    assert weights == [0.4, 0.2, 0.0, 0.0]
    with pytest.raises(ConfigError, match='actor_anchor: 0.4 anchors a fine-tune .* set init_from'):
        ddpg.train(_cfg(tmp, 'unanchored', 300, actor_anchor=0.4))


@pytest.mark.parametrize('wants, sees', [(2, 0), (2, 1), (0, 2)])
def test_a_source_reading_fewer_past_inputs_is_widened_with_zero_weights_and_acts_the_same(tmp_path, wants, sees):
    """From a source that reads the observation only, to a run reading `wants` past commands and `sees` past
    observations."""
    tmp = str(tmp_path)
    source = ddpg.train(_cfg(tmp, 'source', 700))
    started = ddpg.train(_cfg(tmp, 'started', 300, init_from=source, action_history=wants, observation_history=sees))
    ts, _ = load_checkpoint(source)
    tn, mn = load_checkpoint(started)
    assert (mn['action_history'], mn['observation_history']) == (wants, sees)
    obs_dim, act_dim = 4, 1   # InvertedPendulum
    new = wants * act_dim + sees * obs_dim
    for net in ('actor', 'actor_target', 'critic1', 'critic1_target', 'critic2', 'critic2_target'):
        w0, w = ts[net + '.net.0.weight'], tn[net + '.net.0.weight']
        assert w.shape[1] == w0.shape[1] + new, net
        assert torch.equal(w[:, :obs_dim], w0[:, :obs_dim]), net
        assert not w[:, obs_dim:obs_dim + new].any(), net                   # the past commands and observations
        if net.startswith('critic'):
            assert torch.equal(w[:, -act_dim:], w0[:, -act_dim:]), net        # the scored action stays last
    # the same decisions, whatever the past inputs read (to rounding: a wider matmul may sum in another order)
    old = DeterministicActor.from_checkpoint(source).network
    widened = DeterministicActor.from_checkpoint(started).network
    x = torch.randn(64, obs_dim)
    past = torch.rand(64, new) * 2 - 1
    with torch.inference_mode():
        torch.testing.assert_close(widened(torch.cat([x, past], dim=1)), old(x), rtol=0, atol=1e-6)


def test_widening_puts_the_new_commands_before_the_past_observations_and_the_new_observations_last():
    """Actor input [obs 2, a(t-1) 1, o(t-1) 2] -> [obs 2, a(t-1), a(t-2), o(t-1) 2, o(t-2) 2]; a critic's scored
    action stays last."""
    actor = torch.arange(5.0).repeat(3, 1)
    critic = torch.arange(6.0).repeat(3, 1)
    out = ddpg.widen_for_history({'actor.net.0.weight': actor, 'critic1.net.0.weight': critic},
                                 act_dim=1, had=1, wants=2, obs_dim=2, seen=1, sees=2)
    torch.testing.assert_close(out['actor.net.0.weight'][0], torch.tensor([0., 1., 2., 0., 3., 4., 0., 0.]))
    torch.testing.assert_close(out['critic1.net.0.weight'][0], torch.tensor([0., 1., 2., 0., 3., 4., 0., 0., 5.]))


def test_a_learner_fed_from_topics_refuses_init_from():
    from policies.config import ConfigError
    from policies.online import OnlineLearner
    with pytest.raises(ConfigError, match='init_from is for detctl train on an env'):
        OnlineLearner({'init_from': '/some/checkpoint', 'threads': 1})
    with pytest.raises(ConfigError, match='actor_anchor: 0.4 anchors .* a learner fed from topics does not take'):
        OnlineLearner({'actor_anchor': 0.4, 'threads': 1})


def _td7_cfg(tmp, name, total, **sets):
    cfg = load_config('td7', 'InvertedPendulum-v5', sets=[
        'zs_dim=16', 'enc_hidden=16', 'actor_hidden=16', 'critic_hidden=16', 'batch_size=32', 'learning_starts=300',
        'target_update_every=50', 'eval_every=100000', 'eval_episodes=2', 'checkpoint_every=100000',
        'tensorboard=false', 'log_every=100'])
    cfg.update(total_steps=total, run_dir=os.path.join(tmp, name), progress=False, command='test', **sets)
    return cfg


def test_td7_starts_from_a_checkpoint_widened_for_more_past_inputs_with_its_clipping_range(tmp_path):
    """Every network that reads the observation (encoders, actor, critics, their targets, the checkpoint policy)
    gets zero weights on the new inputs and acts as before; the value-clipping range comes along; the first
    steps are the loaded policy's with exploration noise, not uniform."""
    from policies import td7
    tmp = str(tmp_path)
    source = td7.train(_td7_cfg(tmp, 'source', 900))
    started = td7.train(_td7_cfg(tmp, 'started', 300, init_from=source, action_history=1, observation_history=1))
    ts, _ = load_checkpoint(source)
    tn, mn = load_checkpoint(started)
    assert mn['config']['init_from'] == source and mn['updates'] == 0
    obs_dim, act_dim = 4, 1
    widened = {k for k in ts if k.endswith(('.zs1.weight', '.l0.weight')) or k.startswith(('critic.weights.0',
                                                                                             'critic_target.weights.0'))}
    assert {'actor.l0.weight', 'encoder.state.zs1.weight', 'fixed_encoder_target.state.zs1.weight',
            'checkpoint_policy.encoder.zs1.weight', 'checkpoint_policy.actor.l0.weight',
            'critic_target.weights.0'} <= widened
    for k in ts:
        if k not in widened:
            assert torch.equal(ts[k], tn[k]), k
            continue
        w0, w = ts[k], tn[k]
        axis_len = w.shape[1]
        assert axis_len == w0.shape[1] + act_dim + obs_dim, k
        assert torch.equal(w.narrow(1, 0, obs_dim), w0.narrow(1, 0, obs_dim)), k
        assert not w.narrow(1, obs_dim, act_dim + obs_dim).any(), k
        if k.startswith('critic'):
            assert torch.equal(w.narrow(1, axis_len - act_dim, act_dim), w0.narrow(1, w0.shape[1] - act_dim, act_dim))
    state = lambda run: json.load(open(os.path.join(run, 'train_state.json')))['agent']
    for k in ('q_low', 'q_high', 'seen_low', 'seen_high'):
        assert state(started)[k] == state(source)[k], k
    assert state(source)['q_high'] > 1.0
    old = DeterministicActor.from_checkpoint(source).network
    new = DeterministicActor.from_checkpoint(started).network
    x = torch.randn(64, obs_dim)
    with torch.inference_mode():
        torch.testing.assert_close(new(torch.cat([x, torch.rand(64, act_dim + obs_dim)], dim=1)), old(x),
                                   rtol=0, atol=1e-5)
    # the explorer: the current actor reading the fixed encoder (in [-1, 1], as the replay holds actions)
    from policies.checkpoint import load_module_from
    from policies.sale import SaleActor, StateEncoder
    actor = load_module_from(tn, 'actor', SaleActor(obs_dim + act_dim + obs_dim, act_dim, 16, 16))
    encoder = load_module_from(tn, 'fixed_encoder.state', StateEncoder(obs_dim + act_dim + obs_dim, 16, 16))
    with np.load(os.path.join(started, 'replay.npz'), allow_pickle=False) as z:
        obs, act, n = z['obs'], z['act'], int(z['meta'][1])
    with torch.inference_mode():
        o = torch.from_numpy(obs[:n]).float()
        policy = actor(o, encoder(o)).numpy()
    assert np.std(act[:n] - policy) < 0.15, np.std(act[:n] - policy)


def test_td7_init_from_refuses_what_it_cannot_start_from(tmp_path):
    from policies import td7
    tmp = str(tmp_path)
    source = td7.train(_td7_cfg(tmp, 'source', 400))
    with pytest.raises(CheckpointError, match='actor only'):
        td7.train(_td7_cfg(tmp, 'b', 300, init_from=os.path.join(tmp, 'source', 'best')))
    with pytest.raises(CheckpointError, match='sale=True, this run sale=False'):
        td7.train(_td7_cfg(tmp, 's', 300, init_from=source, sale=False))
    with pytest.raises(CheckpointError, match=r'critic.biases.0 has shape \[2, 1, 16\], network expects \[2, 1, 32\]'):
        td7.train(_td7_cfg(tmp, 'w', 300, init_from=source, critic_hidden=32))
    with pytest.raises(CheckpointError, match='a td7 checkpoint; a td3 run starts only from ddpg / td3'):
        ddpg.train(_cfg(tmp, 'd', 300, init_from=source))
    with pytest.raises(CheckpointError, match='a td3 checkpoint; a td7 run starts only from td7'):
        td7.train(_td7_cfg(tmp, 't', 300, init_from=ddpg.train(_cfg(tmp, 'td3', 300))))
    with pytest.raises(CheckpointError, match='reads 1 past observations, this run only 0'):
        td7.train(_td7_cfg(tmp, 'o', 300, init_from=td7.train(_td7_cfg(tmp, 'seeing', 300, observation_history=1))))
    weights_only = os.path.join(tmp, 'weights-only')
    os.makedirs(weights_only)
    for name in ('manifest.json', 'weights.safetensors'):
        shutil.copy(os.path.join(source, name), weights_only)
    with pytest.raises(CheckpointError, match='value-clipping range in train_state.json'):
        td7.train(_td7_cfg(tmp, 'n', 300, init_from=weights_only))
