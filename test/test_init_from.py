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


def test_init_from_refuses_an_actor_only_checkpoint_and_another_action_history(tmp_path):
    tmp = str(tmp_path)
    source = ddpg.train(_cfg(tmp, 'source', 400))
    best = os.path.join(tmp, 'source', 'best')
    assert 'critic1' not in load_manifest(best)['networks']
    with pytest.raises(CheckpointError, match='actor only'):
        ddpg.train(_cfg(tmp, 'b', 300, init_from=best))
    with pytest.raises(CheckpointError, match='reads 0 past commands, this run action_history=1'):
        ddpg.train(_cfg(tmp, 'c', 300, init_from=source, action_history=1))
