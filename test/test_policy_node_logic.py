"""Unit tests of policy_node's pure logic (detctl_ros.policy_logic) with real actors and real MuJoCo envs.

The topic-level behaviour (real processes, real DDS) is in test_policy_node_topics.py; here every rule is
checked against its definition: observation by name == the env's observation, one command per stamp,
each bad-input class -> safe effort + counter, watchdog, effort mapping bit-identical to offline eval.
"""
import gymnasium as gym
import numpy as np
import pytest
import torch

from detctl_ros.policy_logic import (REJECT_REASONS, EffortMapper, ExplorationNoise, LatencyStats, PolicyCore,
                                     RejectCounters, Served, StampGate, Watchdog, bridge_spec_problems,
                                     checkpoint_problems)
from policies.actor import DeterministicActor
from policies.envs import applied_action
from policies.networks import Actor, actor_spec
from sim_bridge import spec as S

torch.set_num_threads(1)
SEC = 1_000_000_000


def make_actor(env_id, kwargs=None, seed=0):
    """A real (untrained, seeded) 400-300 actor with the manifest fields policy_node reads."""
    sp = S.env_spec(env_id, kwargs or {})
    obs_dim, act = sp['observation_spec']['dim'], sp['action_spec']
    torch.manual_seed(seed)
    net = Actor(obs_dim, len(act['joints']), (400, 300), act['low'], act['high'])
    manifest = {'env_id': env_id, 'env_kwargs': kwargs or {}, 'algo': 'td3', **sp,
                'networks': {'actor': actor_spec(obs_dim, len(act['joints']), (400, 300), act['low'], act['high'])},
                'weights_sha256': 'test%d' % seed, 'env_steps': 0}
    return DeterministicActor(net, act, manifest)


def ros_view(env):
    """joint_states arrays (+ odom dict) for the env's current state, as the bridge publishes them."""
    m, d = env.unwrapped.model, env.unwrapped.data
    names = [S.joint_name(m, j) for j in S.one_dof_joints(m)]
    pos = np.array([d.qpos[m.jnt_qposadr[j]] for j in S.one_dof_joints(m)])
    vel = np.array([d.qvel[m.jnt_dofadr[j]] for j in S.one_dof_joints(m)])
    odom = None
    fj = S.free_joint(m)
    if fj is not None:
        qa, va = m.jnt_qposadr[fj], m.jnt_dofadr[fj]
        odom = S.odom_from_free_joint(d.qpos[qa:qa + 7], d.qvel[va:va + 6])
    return names, pos, vel, odom


@pytest.fixture(scope='module')
def hopper():
    return make_actor('Hopper-v5')


def test_lockstep_episode_equals_offline_eval_bit_for_bit(hopper):
    """PolicyCore + bridge-side effort->ctrl reproduces `detctl eval`'s action path exactly."""
    core = PolicyCore(Served(hopper, 'h'))
    amap = S.ActionMap(hopper.manifest['action_spec'])
    env_a, env_b = gym.make('Hopper-v5'), gym.make('Hopper-v5')
    obs_a, _ = env_a.reset(seed=5)
    env_b.reset(seed=5)
    ret_a = ret_b = 0.0
    rng = np.random.default_rng(1)
    for t in range(1000):
        names, pos, vel, _ = ros_view(env_b)
        p = rng.permutation(len(names))  # any joint order on the wire
        d = core.on_joint_state((t + 1) * SEC, [names[i] for i in p], pos[p], vel[p])
        assert d.reason is None and d.obs.tobytes() == np.asarray(obs_a).tobytes()
        ctrl_b = amap.effort_to_ctrl(d.effort)  # what the bridge applies
        ctrl_a = applied_action(hopper.act(obs_a), hopper.manifest['action_spec'])  # what eval applies
        assert ctrl_a.tobytes() == ctrl_b.tobytes()
        obs_a, r_a, term, trunc, _ = env_a.step(ctrl_a)
        _, r_b, _, _, _ = env_b.step(ctrl_b)
        ret_a += r_a
        ret_b += r_b
        if term or trunc:
            break
    assert ret_a == ret_b and t > 3


def test_shuffled_and_extra_joints_give_identical_action_bytes(hopper):
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    a = PolicyCore(Served(hopper, 'h')).on_joint_state(SEC, names, pos, vel)
    p = np.random.default_rng(0).permutation(len(names))
    b = PolicyCore(Served(hopper, 'h')).on_joint_state(
        SEC, [names[i] for i in p] + ['camera_pan'], np.append(pos[p], 7.0), np.append(vel[p], np.nan))
    assert b.reason is None and a.effort.tobytes() == b.effort.tobytes()


def bad_inputs(names, pos, vel):
    """(reason, names, position, velocity) for every malformed joint_states class."""
    nan = pos.copy()
    nan[2] = np.nan
    inf = vel.copy()
    inf[0] = np.inf
    return [
        ('missing_joint', names[1:], pos[1:], vel[1:]),
        ('duplicate_name', names + [names[0]], np.append(pos, 0.0), np.append(vel, 0.0)),
        ('length_mismatch', names, pos[:-1], vel),
        ('length_mismatch', names, pos, []),
        ('non_finite', names, nan, vel),
        ('non_finite', names, pos, inf),
    ]


@pytest.mark.parametrize('mode', ['zero', 'hold'])
def test_every_bad_input_gets_a_safe_command_and_a_counter(hopper, mode):
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    core = PolicyCore(Served(hopper, 'h'), on_bad_input=mode, max_state_age=0.5)
    good = core.on_joint_state(SEC, names, pos, vel)
    stamp = 2 * SEC
    for reason, n, p, v in bad_inputs(names, pos, vel):
        d = core.on_joint_state(stamp, n, p, v)
        assert d.reason == reason
        want = good.effort if mode == 'hold' else np.zeros(3)
        assert d.effort.tobytes() == want.tobytes()
        # the same stamp republished (lockstep handshake) is never answered twice, even after a rejection
        assert core.on_joint_state(stamp, names, pos, vel).effort is None
        stamp += SEC
    d = core.on_joint_state(SEC, names, pos, vel)  # older than the last answered stamp
    assert d.reason == 'out_of_order'
    d = core.on_joint_state(stamp, names, pos, vel, now_ns=stamp + SEC)  # 1 s old, max 0.5 s
    assert d.reason == 'stale'
    # good data afterwards is served normally, with the same action as before
    d = core.on_joint_state(stamp + SEC, names, pos, vel, now_ns=stamp + SEC)
    assert d.reason is None and d.effort.tobytes() == good.effort.tobytes()
    assert core.answered == 2 and core.republished == 6


def test_resend_repeats_the_answer_to_the_newest_stamp_without_a_new_actor_call(hopper):
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    core = PolicyCore(Served(hopper, 'h'))
    assert core.resend() is None  # nothing answered yet: nothing to repeat
    first = core.on_joint_state(SEC, names, pos, vel)
    again = core.on_joint_state(SEC, names, pos + 1.0, vel)  # republished: not answered, marked as such
    assert again.effort is None and again.republished and not first.republished
    stamp, eff = core.resend()
    assert stamp == SEC and eff.tobytes() == first.effort.tobytes() and eff is not first.effort
    assert core.answered == 1  # no second actor call
    bad = core.on_joint_state(2 * SEC, names[1:], pos[1:], vel[1:])  # a rejected state is answered too
    assert bad.reason == 'missing_joint' and core.resend()[0] == 2 * SEC and not core.resend()[1].any()
    core.reset_inputs()
    assert core.resend() is None


def test_actor_nan_never_reaches_the_wire(hopper):
    actor = make_actor('Hopper-v5', seed=1)
    with torch.no_grad():
        actor.network.net[0].bias[0] = float('nan')
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    d = PolicyCore(Served(actor, 'nan')).on_joint_state(SEC, names, pos, vel)
    assert d.reason == 'actor_non_finite' and not d.effort.any()


def test_floating_base_pairs_odom_by_stamp_and_matches_env():
    kwargs = {'include_cfrc_ext_in_observation': False}
    actor = make_actor('Ant-v5', kwargs)
    core = PolicyCore(Served(actor, 'ant'))
    env = gym.make('Ant-v5', **kwargs)
    obs, _ = env.reset(seed=2)
    for t in range(1, 30):
        names, pos, vel, odom = ros_view(env)
        if t % 2:  # joint_states first: waits for odometry of the same stamp
            assert core.on_joint_state(t * SEC, names, pos, vel).effort is None
            d = core.on_odom(t * SEC, odom)
        else:      # odometry first
            assert core.on_odom(t * SEC, odom) is None
            d = core.on_joint_state(t * SEC, names, pos, vel)
        assert d.reason is None
        np.testing.assert_allclose(d.obs, obs, rtol=1e-12, atol=1e-12)
        assert d.action.tobytes() == actor.act(d.obs).tobytes()
        obs, *_ = env.step(S.ActionMap(actor.manifest['action_spec']).effort_to_ctrl(d.effort))
    names, pos, vel, odom = ros_view(env)
    bad = dict(odom, orientation=np.zeros(4))
    assert core.on_joint_state(100 * SEC, names, pos, vel).effort is None
    d = core.on_odom(100 * SEC, bad)
    assert d.reason == 'bad_odom' and not d.effort.any()
    d = core.on_odom(101 * SEC, dict(odom, linear=np.array([np.nan, 0, 0])))  # before its state: counted now
    assert d.reason == 'bad_odom' and d.effort is None
    d = core.on_joint_state(101 * SEC, names, pos, vel)  # ... which then gets the safe effort at once, quietly
    assert d.reason is None and not d.effort.any() and d.obs is None
    core.on_odom(103 * SEC, odom)
    d = core.on_joint_state(102 * SEC, names, pos, vel)  # its odometry is gone for good
    assert d.reason == 'missing_odom' and not d.effort.any()
    # odometry of the waiting state came, then a newer one before the state could be served: still paired
    core.on_odom(104 * SEC, odom)
    core.on_odom(105 * SEC, dict(odom, position=np.array([9.0, 9.0, 9.0])))
    d = core.on_joint_state(104 * SEC, names, pos, vel)
    assert d.reason is None and d.obs[:1] == pytest.approx([odom['position'][2]])  # z of stamp 104's odom


def test_simulator_only_elements_pair_with_odom_by_stamp_in_any_order_and_match_env():
    """Humanoid's full observation: 286 of 348 values (com inertia/velocity, contact forces) come from the
    bridge's observation_extras; a state is served once its odometry and extras of the same stamp are in."""
    actor = make_actor('Humanoid-v5')
    core = PolicyCore(Served(actor, 'humanoid'))
    assert core.served.obs.needs_extras and len(core.served.obs.extra_index) == 286
    env = gym.make('Humanoid-v5')
    m = env.unwrapped.model
    vadr = [m.jnt_dofadr[j] for j in S.one_dof_joints(m)]
    obs, _ = env.reset(seed=3)
    extra_at = core.served.obs.extra_index
    for t in range(1, 13):
        names, pos, vel, odom = ros_view(env)
        eff = env.unwrapped.data.qfrc_actuator[vadr]
        msgs = [lambda: core.on_joint_state(t * SEC, names, pos, vel, eff), lambda: core.on_odom(t * SEC, odom),
                lambda: core.on_extras(t * SEC, obs[extra_at])]
        order = [(0, 1, 2), (2, 1, 0), (1, 0, 2), (2, 0, 1)][t % 4]
        out = [msgs[k]() for k in order]
        assert all(o is None or o.effort is None for o in out[:2]), order  # nothing before the last one
        d = out[2]
        assert d.reason is None, d.detail
        np.testing.assert_allclose(d.obs, obs, rtol=1e-12, atol=1e-12)
        assert d.action.tobytes() == actor.act(d.obs).tobytes()
        obs, _, term, _, _ = env.step(S.ActionMap(actor.manifest['action_spec']).effort_to_ctrl(d.effort))
        if term:
            break
    names, pos, vel, odom = ros_view(env)
    eff = env.unwrapped.data.qfrc_actuator[vadr]
    good = obs[extra_at]
    # malformed extras for the waiting state: answered at once with the safe effort
    core.on_odom(100 * SEC, odom)
    assert core.on_joint_state(100 * SEC, names, pos, vel, eff).effort is None
    d = core.on_extras(100 * SEC, good[:-1])
    assert d.reason == 'bad_extras' and not d.effort.any() and '285 values' in d.detail
    core.on_odom(101 * SEC, odom)
    assert core.on_joint_state(101 * SEC, names, pos, vel, eff).effort is None
    d = core.on_extras(101 * SEC, np.where(np.arange(286) == 5, np.nan, good))
    assert d.reason == 'bad_extras' and not d.effort.any()
    # NaN extras for no waiting state: counted only, not an answer
    assert core.on_extras(102 * SEC, np.full(286, np.inf)).effort is None
    # the extras of a state were lost (newer ones came): it is answered safely, not left waiting
    core.on_odom(103 * SEC, odom)
    core.on_extras(104 * SEC, good)
    d = core.on_joint_state(103 * SEC, names, pos, vel, eff)
    assert d.reason == 'missing_extras' and not d.effort.any()
    # they were lost while the state waited: newer ones mean the sim moved on, so no answer (it would land on
    # the next state), counted
    core.on_odom(105 * SEC, odom)
    assert core.on_joint_state(105 * SEC, names, pos, vel, eff).effort is None
    d = core.on_extras(106 * SEC, good)
    assert d.reason == 'missing_extras' and d.effort is None and 'superseded' in d.detail
    # malformed extras before their state (the bridge's order): counted on arrival, the state answered at once
    core.on_odom(107 * SEC, odom)
    d = core.on_extras(107 * SEC, np.full(286, np.nan))
    assert d.reason == 'bad_extras' and d.effort is None
    d = core.on_joint_state(107 * SEC, names, pos, vel, eff)
    assert d.reason is None and not d.effort.any() and d.obs is None
    # a state whose companions never come is answered safely on expiry (the node's watchdog_timeout)
    assert core.on_joint_state(108 * SEC, names, pos, vel, eff).effort is None
    d = core.expire_pending()
    assert d.reason == 'missing_extras' and not d.effort.any() and core.pending is None
    assert core.expire_pending() is None
    # a spec mismatch answers at once, without waiting for extras that may never come
    core.blocked = 'test'
    d = core.on_joint_state(109 * SEC, names, pos, vel, eff)
    assert d.reason == 'spec_mismatch' and not d.effort.any()


def test_extras_that_came_before_a_hot_reload_to_an_actor_needing_them_are_used():
    ros_kwargs = dict(include_cinert_in_observation=False, include_cvel_in_observation=False,
                      include_cfrc_ext_in_observation=False)
    core = PolicyCore(Served(make_actor('Humanoid-v5', ros_kwargs), 'ros-obs'))
    full = make_actor('Humanoid-v5', seed=1)
    env = gym.make('Humanoid-v5')
    obs, _ = env.reset(seed=4)
    m = env.unwrapped.model
    names, pos, vel, odom = ros_view(env)
    eff = env.unwrapped.data.qfrc_actuator[[m.jnt_dofadr[j] for j in S.one_dof_joints(m)]]
    extras = obs[S.ObservationBuilder(full.manifest['observation_spec']).extra_index]
    assert core.on_extras(SEC, extras) is None and core.on_odom(SEC, odom) is None
    core.swap(Served(full, 'full'))  # between the state's companions and the state
    d = core.on_joint_state(SEC, names, pos, vel, eff)
    assert d.reason is None
    np.testing.assert_allclose(d.obs, obs, rtol=1e-12, atol=1e-12)


def test_simulator_only_elements_need_allow_extras_and_a_simulator_that_publishes_them():
    m = make_actor('Humanoid-v5').manifest
    assert 'not observable' in checkpoint_problems(m)[0] and '286 in all' in checkpoint_problems(m)[0]
    assert checkpoint_problems(m, allow_extras=True) == []
    sim = {**S.env_spec('Humanoid-v5'), 'observation_extras': True}
    assert bridge_spec_problems(sim, m) == (None, [])
    assert 'does not publish' in bridge_spec_problems({**sim, 'observation_extras': False}, m)[1][0]
    ros_obs = S.env_spec('Humanoid-v5', {'include_cfrc_ext_in_observation': False})
    assert '!=' in bridge_spec_problems({**ros_obs, 'observation_extras': True}, m)[1][0]


def test_stamp_gate():
    g = StampGate()
    assert g.classify(5) == 'new'
    g.accept(5)
    assert (g.classify(5), g.classify(4), g.classify(6)) == ('duplicate', 'out_of_order', 'new')


def test_watchdog_fires_once_per_silence():
    w = Watchdog(0.5)
    assert not w.check(100.0)  # never before the first input
    w.feed(0.0)
    assert not w.check(0.49)
    assert w.check(0.5) and not w.check(0.6) and not w.check(5.0)
    w.feed(6.0)
    assert not w.check(6.1) and w.check(6.6)
    assert not Watchdog(0.0).check(1e9)


def test_reject_counters_throttle_per_reason():
    c = RejectCounters(throttle_s=1.0)
    assert c.count('non_finite', 0.0) == 0          # first: logged
    assert c.count('non_finite', 0.1) is None       # throttled
    assert c.count('missing_joint', 0.2) == 0       # another reason has its own throttle
    assert c.count('non_finite', 0.5) is None
    assert c.count('non_finite', 1.1) == 2          # logged again, mentioning the 2 suppressed
    assert c.counts['non_finite'] == 4 and c.total == 5
    assert set(REJECT_REASONS) <= set(c.counts)


def test_latency_percentiles():
    s = LatencyStats(capacity=100)
    assert np.isnan(s.percentile(50))
    for v in range(1, 201):  # ring keeps the last 100: 101..200
        s.add(float(v))
    assert s.percentile(50) == pytest.approx(150.5) and s.percentile(99) == pytest.approx(199.01)


def test_effort_mapper_gear_order_and_clamp(hopper):
    act = hopper.manifest['action_spec']
    rev = list(reversed(act['joints']))
    m = EffortMapper(act, rev)
    e = m(np.array([0.5, -1.0, 2.0]))  # last one outside the box: clamped to its effort range
    gear = np.array(act['gear'])
    want = np.clip(np.array([0.5, -1.0, 2.0]) * gear, -gear, gear)[::-1]
    assert e.tobytes() == want.tobytes()
    with pytest.raises(ValueError):
        EffortMapper(act, rev[:2])


def test_exploration_noise_seeded_annealed_clipped():
    a = ExplorationNoise([-1, -1], [1, 1], 0.4, 0.1, anneal_steps=100, seed=3)
    b = ExplorationNoise([-1, -1], [1, 1], 0.4, 0.1, anneal_steps=100, seed=3)
    xs = [a(np.array([0.9, 0.0])) for _ in range(200)]
    ys = [b(np.array([0.9, 0.0])) for _ in range(200)]
    assert np.array_equal(xs, ys) and np.max(np.abs(xs)) <= 1.0
    assert a.sigma() == pytest.approx(0.1)
    c = ExplorationNoise([-1], [1], 0.4, 0.1, anneal_steps=100, seed=3)
    c.steps = 50
    assert c.sigma() == pytest.approx(0.25)
    assert np.std(np.array(xs)[100:, 1]) == pytest.approx(0.1, rel=0.3)


def test_exploration_warmup_is_uniform_in_the_box_then_gaussian():
    n = ExplorationNoise([-1, -2], [1, 0], 0.1, seed=4, warmup_steps=500)
    assert n.warming_up()
    warm = np.array([n(None) for _ in range(500)])  # the actor is not needed during warm-up
    assert not n.warming_up() and n.steps == 500
    assert (warm >= [-1, -2]).all() and (warm <= [1, 0]).all()
    assert warm.mean(0) == pytest.approx([0.0, -1.0], abs=0.1)
    assert warm.std(0) == pytest.approx([2 / 12 ** 0.5, 2 / 12 ** 0.5], rel=0.1)   # uniform, not N(0, 0.1)
    after = np.array([n(np.array([0.5, -1.0])) for _ in range(300)])
    assert after.std(0) == pytest.approx([0.1, 0.1], rel=0.25)
    rng = np.random.default_rng(4)                                           # one seeded stream, in order
    assert warm[0].tobytes() == rng.uniform([-1, -2], [1, 0]).tobytes()


def test_checkpoint_problems(hopper):
    m = hopper.manifest
    assert checkpoint_problems(m) == []
    assert checkpoint_problems(m, seen_joints=['rootx', 'rootz', 'rooty', 'thigh_joint', 'leg_joint', 'foot_joint'])\
        == []
    assert 'foot_joint' in checkpoint_problems(m, seen_joints=['rootx', 'rootz', 'rooty', 'thigh_joint',
                                                               'leg_joint'])[0]
    assert 'command joints' in checkpoint_problems(m, command_joints=['thigh_joint'])[0]
    full_ant = S.env_spec('Ant-v5')  # contact forces are not on any topic
    assert 'not observable' in checkpoint_problems({**m, **full_ant, 'networks': {}})[0]
    assert checkpoint_problems({**m, 'action_spec': {'low': [-1], 'high': [1], 'joints': None}})


def test_simulator_spec_check(hopper):
    m = hopper.manifest
    doc = {'command_joints': ['foot_joint', 'leg_joint', 'thigh_joint'], 'action_spec': m['action_spec']}
    assert bridge_spec_problems(doc, m) == (['foot_joint', 'leg_joint', 'thigh_joint'], [])
    other = dict(m['action_spec'], gear=[200.0, 200.0, 100.0])
    cj, probs = bridge_spec_problems({'action_spec': other}, m)
    assert cj is None and 'foot_joint' in probs[0] and 'gear' in probs[0]
    assert bridge_spec_problems({'command_joints': ['slider']}, m)[1]
    # a blocked core answers every state safely
    env = gym.make('Hopper-v5')
    env.reset(seed=0)
    names, pos, vel, _ = ros_view(env)
    core = PolicyCore(Served(hopper, 'h'))
    core.blocked = probs[0]
    d = core.on_joint_state(SEC, names, pos, vel)
    assert d.reason == 'spec_mismatch' and not d.effort.any()
