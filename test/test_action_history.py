"""An actor that reads its last k actions and last m observations (config `action_history`,
`observation_history`): the training env's observation layout, the served actor's own record of its outputs and
inputs (the same input bytes from the same commands), its reset at episode starts, the refusals (exploring,
learning from topics), and episodes over topics equal to `detctl eval`'s."""
import gymnasium as gym
import numpy as np
import pytest
import torch

from policies.action_history import (History, RememberingActor, history_steps, normalise, observation_steps,
                                     with_memory)
from policies.envs import MemoryObservation, env_spec_for, make_env

torch.set_num_threads(1)


def test_history_is_newest_first_normalised_and_clipped():
    h = History(2, low=[-2.0, 0.0], high=[2.0, 1.0])
    np.testing.assert_array_equal(h.values, np.zeros(4))
    h.push([1.0, 0.75])
    h.push([-4.0, 0.0])           # beyond the range: clipped to -1 in the actor's units
    np.testing.assert_array_equal(h.values, [-1.0, -1.0, 0.5, 0.5])
    np.testing.assert_array_equal(h.extend(np.array([[7.0], [8.0]])), [7.0, 8.0, -1.0, -1.0, 0.5, 0.5])
    h.reset()
    np.testing.assert_array_equal(h.values, np.zeros(4))
    np.testing.assert_array_equal(normalise([0.5], [0.0], [1.0]), [0.0])
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match='action_history'):
            History(bad, [-1.0], [1.0])


def test_observation_record_follows_the_commands_newest_first():
    h = History(1, low=[-1.0], high=[1.0], observations=2, obs_dim=2)
    assert h.values.size == 1 + 4
    h.observe([1.0, 2.0])
    h.push([0.5])
    h.observe([3.0, 4.0])
    np.testing.assert_array_equal(h.extend([9.0, 9.0]), [9.0, 9.0, 0.5, 3.0, 4.0, 1.0, 2.0])
    seen_only = History(0, low=[-1.0], high=[1.0], observations=1, obs_dim=2)
    seen_only.push([1.0])                      # reads no commands: nothing to record
    seen_only.observe([5.0, 6.0])
    np.testing.assert_array_equal(seen_only.values, [5.0, 6.0])
    # a hot reload continues what both records hold
    longer = History(2, low=[-1.0], high=[1.0], observations=3, obs_dim=2)
    longer.continue_from(h)
    np.testing.assert_array_equal(longer.values, [0.5, 0.0, 3.0, 4.0, 1.0, 2.0, 0.0, 0.0])
    other_size = History(1, low=[-1.0], high=[1.0], observations=1, obs_dim=3)
    other_size.continue_from(h)
    np.testing.assert_array_equal(other_size.values, [0.5, 0.0, 0.0, 0.0])
    for bad in ({'observations': -1, 'obs_dim': 2}, {'observations': 1, 'obs_dim': 0}):
        with pytest.raises(ValueError, match='observation_history'):
            History(1, [-1.0], [1.0], **bad)
    with pytest.raises(ValueError, match='at least one'):
        History(0, [-1.0], [1.0], observations=0, obs_dim=2)


def test_a_fallback_command_keeps_one_observation_entry_per_step():
    """A fallback after the actor was shown the step's observation (its output was unusable) records only the
    command; a fallback for a step it was not shown holds the newest observation for it."""
    class NaNActor:
        def __init__(self, obs_dim):
            self.obs_dim, self.answer = obs_dim, np.array([0.5])

        def act(self, x):
            return self.answer
    actor = RememberingActor(NaNActor(2 + 1 + 4), 1, [-1.0], [1.0], observations=2)
    actor.act(np.array([1.0, 2.0]))                       # shown, answered: both recorded
    np.testing.assert_array_equal(actor.history.values, [0.5, 1.0, 2.0, 0.0, 0.0])
    actor.actor.answer = np.array([np.nan])
    actor.act(np.array([3.0, 4.0]))                       # shown, no usable answer
    actor.history.push_fallback([0.0])
    np.testing.assert_array_equal(actor.history.values, [0.0, 3.0, 4.0, 1.0, 2.0])
    actor.history.push_fallback([-1.0])                   # not shown (a bad state): the newest is held
    np.testing.assert_array_equal(actor.history.values, [-1.0, 3.0, 4.0, 3.0, 4.0])
    actor.actor.answer = np.array([0.25])
    assert actor.act(np.array([5.0, 6.0]))[0] == 0.25
    np.testing.assert_array_equal(actor.history.values, [0.25, 5.0, 6.0, 3.0, 4.0])
    held = History(1, [-1.0], [1.0], observations=2, obs_dim=1)
    held.observe([7.0])
    held.push([0.0])
    held.push_fallback([0.0])
    np.testing.assert_array_equal(held.values, [0.0, 7.0, 7.0])
    # an actor reading past observations only: a completed step is complete too
    seen_only = RememberingActor(NaNActor(2 + 4), 0, [-1.0], [1.0], observations=2)
    seen_only.act(np.array([1.0, 2.0]))
    seen_only.history.push_fallback([0.0])
    np.testing.assert_array_equal(seen_only.history.values, [1.0, 2.0, 1.0, 2.0])


def test_training_env_shows_the_last_observations_after_the_commands():
    env = make_env('Hopper-v5', randomize={'action_delay': 1}, action_history=1, observation_history=2)
    assert isinstance(env, MemoryObservation) and env.observation_space.shape == (11 + 3 + 22,)
    o0, _ = env.reset(seed=0)
    np.testing.assert_array_equal(o0[11:], np.zeros(25))
    a = np.array([0.5, -0.25, 1.0])
    o1, *_ = env.step(a)
    np.testing.assert_array_equal(o1[11:14], a)
    np.testing.assert_array_equal(o1[14:], np.concatenate([o0[:11], np.zeros(11)]))
    o2, *_ = env.step(a)
    np.testing.assert_array_equal(o2[14:], np.concatenate([o1[:11], o0[:11]]))
    o0, _ = env.reset(seed=1)
    np.testing.assert_array_equal(o0[11:], np.zeros(25))
    assert env_spec_for('Hopper-v5', {}, env)['observation_spec']['dim'] == 11


def test_training_env_records_commands_before_the_simulated_delay():
    env = make_env('Hopper-v5', randomize={'action_delay': 1}, action_history=2)
    assert isinstance(env, MemoryObservation) and env.observation_space.shape == (17,)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[11:], np.zeros(6))
    a1, a2 = np.array([0.5, -0.25, 1.0]), np.array([-1.0, 0.0, 0.125])
    obs, *_ = env.step(a1)
    np.testing.assert_array_equal(obs[11:], np.concatenate([a1, np.zeros(3)]))
    obs, *_ = env.step(a2)
    np.testing.assert_array_equal(obs[11:], np.concatenate([a2, a1]))   # commanded, not the delayed ones applied
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[11:], np.zeros(6))
    # the manifest's observation_spec is the env's own: the history is the actor's
    assert env_spec_for('Hopper-v5', {}, env)['observation_spec']['dim'] == 11


def _actor(obs_dim, act_dim, low, high):
    from policies.actor import DeterministicActor
    from policies.networks import Actor
    torch.manual_seed(0)
    net = Actor(obs_dim, act_dim, hidden=[32, 32], action_low=low, action_high=high)
    return DeterministicActor(net, {'low': list(low), 'high': list(high)})


@pytest.mark.parametrize('env_id,steps,observations', [('Hopper-v5', 2, 0), ('InvertedPendulum-v5', 2, 0),
                                                        ('Hopper-v5', 1, 2), ('InvertedPendulum-v5', 0, 1)])
def test_served_actor_builds_the_training_envs_inputs_from_its_own_outputs(env_id, steps, observations):
    """A RememberingActor on the plain env gives, command for command, the bytes the bare network gives on the
    training env's extended observation; reset() starts each episode from no commands and no observations.
    (Actions in [-1, 1] on Hopper, [-3, 3] on InvertedPendulum.)"""
    space = gym.make(env_id)
    obs_dim, act_dim = space.observation_space.shape[0], space.action_space.shape[0]
    low, high = space.action_space.low.astype(np.float64), space.action_space.high.astype(np.float64)
    bare = _actor(obs_dim * (1 + observations) + steps * act_dim, act_dim, low, high)
    served = with_memory(bare, steps=steps, observations=observations)
    assert isinstance(served, RememberingActor) and served.obs_dim == obs_dim
    for seed in (0, 1):   # two episodes: the second must not see the first one's commands
        plain = gym.make(env_id)
        extended = make_env(env_id, action_history=steps, observation_history=observations)
        o1, _ = plain.reset(seed=seed)
        o2, _ = extended.reset(seed=seed)
        served.reset()
        for _ in range(40):
            a1, a2 = served.act(o1), bare.act(o2)
            assert a1.tobytes() == a2.tobytes()
            o1, _, t1, _, _ = plain.step(a1)
            o2, _, t2, _, _ = extended.step(a2)
            if t1 or t2:
                assert t1 and t2
                break
    with pytest.raises(ValueError, match='remembered actions'):
        served.act(np.zeros(obs_dim + 1))


def _remembering_hopper(seed=0, steps=2, observations=0):
    from policies.networks import Actor, actor_spec
    from sim_bridge import spec as S
    sp = S.env_spec('Hopper-v5', {})
    act = sp['action_spec']
    torch.manual_seed(seed)
    n_in = 11 * (1 + observations) + steps * 3
    net = Actor(n_in, 3, (64, 64), act['low'], act['high'])
    manifest = {'env_id': 'Hopper-v5', 'env_kwargs': {}, 'algo': 'td3', **sp, 'action_history': steps,
                'observation_history': observations,
                'networks': {'actor': actor_spec(n_in, 3, (64, 64), act['low'], act['high'])},
                'weights_sha256': 'test%d' % seed, 'env_steps': 0}
    from policies.actor import DeterministicActor
    return with_memory(DeterministicActor(net, act, manifest))


def test_policy_core_record_episode_end_fallbacks_and_hot_reload():
    """policy_node's decisions: the record is cleared before the first state after a simulator's episode end
    even when the summary is taken before that episode's last state is answered; a fallback command sent is
    recorded (in the actor's units); a hot reload keeps the commands already sent."""
    from detctl_ros.policy_logic import PolicyCore, Served
    from test_policy_node_logic import ros_view
    SEC = 1_000_000_000
    core = PolicyCore(Served(_remembering_hopper(), 'a'))
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    record = lambda: core.served.actor.history.values.copy()
    d1 = core.on_joint_state(1 * SEC, names, pos, vel)
    assert d1.reason is None
    np.testing.assert_array_equal(record()[:3], d1.action)
    core.episode_start(2 * SEC)        # the summary of an episode whose last state (2 s) is not answered yet
    d2 = core.on_joint_state(2 * SEC, names, pos, vel)
    np.testing.assert_array_equal(record(), np.concatenate([d2.action, d1.action]))   # still this episode's
    d3 = core.on_joint_state(3 * SEC, names, pos, vel)    # the next episode's first state
    np.testing.assert_array_equal(record(), np.concatenate([d3.action, np.zeros(3)]))
    # a fallback (NaN in a joint the observation reads): zero effort sent, zero recorded
    bad = pos.copy()
    bad[3] = np.nan
    d4 = core.on_joint_state(4 * SEC, names, bad, vel)
    assert d4.reason == 'non_finite' and not d4.effort.any()
    np.testing.assert_array_equal(record(), np.concatenate([np.zeros(3), d3.action]))
    # hot reload: another actor with the same joints continues the record
    core.swap(Served(_remembering_hopper(seed=1), 'b'))
    np.testing.assert_array_equal(record(), np.concatenate([np.zeros(3), d3.action]))
    core.reset_inputs()                # deactivation
    np.testing.assert_array_equal(record(), np.zeros(6))


def test_policy_core_holds_the_newest_observation_for_a_fallback_step():
    """An actor reading its last command and last two observations: a state the actor is not shown (NaN in a
    joint it reads) records the fallback command and the newest observation again, one entry per step as in
    training; a state it is shown is recorded as it was built."""
    from detctl_ros.policy_logic import PolicyCore, Served
    from test_policy_node_logic import ros_view
    SEC = 1_000_000_000
    core = PolicyCore(Served(_remembering_hopper(steps=1, observations=2), 'a'))
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    record = lambda: core.served.actor.history.values.copy()
    d1 = core.on_joint_state(1 * SEC, names, pos, vel)
    np.testing.assert_array_equal(record(), np.concatenate([d1.action, d1.obs, np.zeros(11)]))
    bad = pos.copy()
    bad[3] = np.nan
    d2 = core.on_joint_state(2 * SEC, names, bad, vel)
    assert d2.reason == 'non_finite'
    np.testing.assert_array_equal(record(), np.concatenate([np.zeros(3), d1.obs, d1.obs]))
    d3 = core.on_joint_state(3 * SEC, names, pos, vel)
    np.testing.assert_array_equal(record(), np.concatenate([d3.action, d3.obs, d1.obs]))
    # a hot reload to an actor of the same layout keeps both; core.reset_inputs() clears both
    core.swap(Served(_remembering_hopper(seed=1, steps=1, observations=2), 'b'))
    np.testing.assert_array_equal(record(), np.concatenate([d3.action, d3.obs, d1.obs]))
    core.reset_inputs()
    np.testing.assert_array_equal(record(), np.zeros(3 + 22))


def test_a_summary_is_taken_before_a_state_that_arrived_with_it():
    """The wait-set loop takes its hot subscriptions in order, one message each per pass: with the summary
    first, a next episode's first state that is ready in the same pass meets a cleared record."""
    from types import SimpleNamespace
    from detctl_ros.policy_node import hot_subscriptions
    node = SimpleNamespace(**{'sub_' + k: k for k in ('episodes', 'joints', 'odom', 'extras')},
                           on_episode=None, on_joint_state=None, on_odom=None, on_extras=None)
    order = [sub for sub, _ in hot_subscriptions(node)]
    assert order.index('episodes') < order.index('joints'), order


def test_manifest_steps_are_checked():
    assert history_steps({}) == 0 and history_steps({'action_history': 2}) == 2
    assert observation_steps({}) == 0 and observation_steps({'observation_history': 1}) == 1
    for bad in (-1, 1.5, 'two', True):
        with pytest.raises(ValueError, match='action_history'):
            history_steps({'action_history': bad})
        with pytest.raises(ValueError, match='observation_history'):
            observation_steps({'observation_history': bad})


def test_servable_dims_and_refusals():
    from detctl_ros.policy_logic import Served, checkpoint_problems
    from policies.config import ConfigError
    from policies.online import OnlineLearner
    import json
    import os
    shipped = json.load(open(os.path.join(os.path.dirname(__file__), '..', 'results', 'actors', 'Hopper-v5',
                                          'manifest.json')))
    spec = {k: shipped[k] for k in ('observation_spec', 'action_spec')}
    remembering = {**spec, 'action_history': 2, 'networks': {'actor': {'obs_dim': 17, 'act_dim': 3}}}
    assert checkpoint_problems(remembering) == []
    assert 'actor obs_dim 11 != observation_spec dim 11 + 6 remembered' in ' '.join(checkpoint_problems(
        {**remembering, 'networks': {'actor': {'obs_dim': 11, 'act_dim': 3}}}))
    assert 'action_history' in ' '.join(checkpoint_problems({**remembering, 'action_history': 'x'}))
    seeing = {**remembering, 'observation_history': 1, 'networks': {'actor': {'obs_dim': 28, 'act_dim': 3}}}
    assert checkpoint_problems(seeing) == []
    assert '+ 17 remembered values' in ' '.join(checkpoint_problems(
        {**seeing, 'networks': {'actor': {'obs_dim': 17, 'act_dim': 3}}}))
    actor = with_memory(_actor(17, 3, np.full(3, -1.0), np.full(3, 1.0)), remembering)
    actor.manifest = remembering
    with pytest.raises(ValueError, match='deterministically only'):
        Served(actor, 'x', explore=object())
    with pytest.raises(ConfigError, match='train such an actor offline'):
        OnlineLearner({'action_history': 1, 'threads': 1})
    with pytest.raises(ConfigError, match='observation_history.*train such an actor offline'):
        OnlineLearner({'observation_history': 1, 'threads': 1})


@pytest.mark.parametrize('memory', [('action_history=2',), ('action_history=1', 'observation_history=1')])
def test_episodes_over_topics_equal_detctl_eval(tmp_path_factory, tmp_path, memory):
    """Lockstep, three episodes of a briefly trained actor that reads its last two actions (or its last action
    and its last observation): each return and length is `detctl eval`'s for the episode's seed, bit for bit
    (policy_node resets the record at each `episodes` summary)."""
    from policy_node_harness import ckpt_for
    from test_policy_node_lockstep import detctl_eval, run_lockstep
    ckpt = ckpt_for(tmp_path_factory, 'Hopper-v5', extra=sum((('--set', m) for m in memory), ()))
    from policies.checkpoint import load_manifest
    manifest = load_manifest(ckpt)
    for m in memory:
        key, n = m.split('=')
        assert manifest[key] == int(n)
    policy, bridge, probe = run_lockstep(ckpt, 'Hopper-v5', 5, str(tmp_path))
    try:
        assert probe.spin_until(lambda: len(probe.episodes) >= 3 or not bridge.alive(), 120), \
            bridge.text() + policy.text()
        for ep in probe.episodes[:3]:
            want_ret, want_len = detctl_eval(ckpt, ep['seed'])
            assert (ep['return'], ep['length']) == (want_ret, want_len), (ep, want_ret, want_len)
    finally:
        bridge.stop()
        policy.stop()


def test_sim_policy_episodes_equal_detctl_eval(tmp_path_factory, tmp_path):
    """sim_policy (bridge and policy in one process and thread): an episode's summary and its last state are
    taken in the same pass, and the record must be cleared after that state's answer, not before. Three
    episodes, each `detctl eval`'s bit for bit."""
    from policy_node_harness import Proc, ckpt_for
    from test_policy_node_lockstep import EpisodeProbe, detctl_eval
    from std_srvs.srv import Trigger
    ckpt = ckpt_for(tmp_path_factory, 'Hopper-v5', extra=('--set', 'action_history=2'))
    probe = EpisodeProbe()
    proc = Proc('sim_policy', {'checkpoint': ckpt, 'env': 'Hopper-v5', 'seed': 6, 'start_paused': True},
                str(tmp_path))
    try:
        probe.wait_for_node()
        node = probe.node
        assert probe.spin_until(lambda: node.count_publishers('episodes') or not proc.alive(), 60), proc.text()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        probe.spin_for(0.5)
        assert probe.call(node.create_client(Trigger, '/resume'), Trigger.Request(), 30).success
        assert probe.spin_until(lambda: len(probe.episodes) >= 3 or not proc.alive(), 120), proc.text()
        for ep in probe.episodes[:3]:
            want_ret, want_len = detctl_eval(ckpt, ep['seed'])
            assert (ep['return'], ep['length']) == (want_ret, want_len), (ep, want_ret, want_len)
    finally:
        probe.close()
        proc.stop()
