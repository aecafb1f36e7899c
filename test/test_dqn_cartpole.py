"""Each DQN variant (dqn, ddqn, dueling, dddqn) learns CartPole-v1 to >= 400, fixed seed, one thread.

Training stops once a periodic 10-episode greedy evaluation reaches 475 (or at 50k steps); the saved
checkpoint is then re-evaluated here on other episode seeds through load_policy / make_eval_env."""
import numpy as np
import pytest

from policies import dqn
from policies.checkpoint import load_manifest
from policies.config import load_config
from policies.evaluate import evaluate


@pytest.mark.slow
@pytest.mark.parametrize('algo', ['dqn', 'ddqn', 'dueling', 'dddqn'])
def test_variant_learns_cartpole(algo, tmp_path):
    cfg = load_config(algo, 'CartPole-v1', None, ['seed=0'])
    cfg.update(run_dir=str(tmp_path / algo), resume=None, command='pytest', progress=False)
    final = dqn.train(cfg)
    m = load_manifest(final)
    assert m['config']['double'] == (algo in ('ddqn', 'dddqn'))
    assert m['networks']['q']['dueling'] == (algo in ('dueling', 'dddqn'))
    policy = dqn.load_policy(final)
    assert policy.epsilon == 0.0
    rets = evaluate(policy, dqn.make_eval_env(m), 10, seed=777)
    assert np.mean(rets) >= 400, (algo, m['env_steps'], rets)
