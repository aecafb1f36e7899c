"""init_from: a new run starts from another checkpoint's networks (fine-tuning), with everything else fresh."""
import os

import numpy as np
import pytest
import torch

from policies import ddpg
from policies.actor import DeterministicActor
from policies.checkpoint import CheckpointError, load_checkpoint, load_manifest
from policies.config import load_config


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
