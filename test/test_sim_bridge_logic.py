"""Unit tests of the bridge's pure parts: command checks, seeds, episodes, the transition message."""
import array
import math
import os

import gymnasium as gym
import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from detctl_ros.transition_msg import FIELDS, TransitionError, new_session, pack_transition, unpack_transition
from sim_bridge import spec as S
from sim_bridge.bridge import Bridge, Sim, episode_seed

MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'sim_bridge', 'models',
                     'cart_arm.xml')


@pytest.fixture(scope='module')
def hopper():
    return Bridge(Sim(env_id='Hopper-v5'), seed=3)


def test_command_checks(hopper):
    b = hopper
    assert b.check_command([])[1] == 'empty'
    assert b.check_command([1.0, 2.0])[1] == 'wrong_length'
    for bad in ([math.nan, 0, 0], [0, math.inf, 0], [0, 0, -math.inf]):
        assert b.check_command(bad)[1] == 'non_finite'
    assert b.check_command([2001.0, 0, 0])[1] == 'absurd_magnitude'  # > 10 x 200 N·m
    ctrl, reason = b.check_command(array.array('d', [100.0, -50.0, 1999.0]))
    assert reason is None
    np.testing.assert_array_equal(ctrl, [0.5, -0.25, 1.0])  # the last one clamped, not refused
    assert b.counters['commands_clamped'] >= 1
    for reason in ('empty', 'wrong_length', 'non_finite', 'absurd_magnitude', 'burst', 'before_first_state'):
        assert b.describe_reject(reason, [1.0])


def test_command_order_permutation():
    sim = Sim(model_path=MODEL, control_period=0.02)
    assert sim.action_map.joints == ['shoulder', 'cart_slide'] and sim.n_substeps == 4
    b = Bridge(sim, command_joints=['cart_slide', 'shoulder'])
    ctrl, _ = b.check_command([10.0, 2.5])  # cart 10 N, shoulder 2.5 N·m
    np.testing.assert_array_equal(ctrl, [0.5, 0.5])  # actuator order: shoulder/5, cart/20
    with pytest.raises(S.SpecError, match='permutation'):
        Bridge(sim, command_joints=['cart_slide', 'elbow'])


def test_episode_seeds():
    assert episode_seed(7, 0) == 7
    seeds = {episode_seed(s, k) for s in range(4) for k in range(1, 50)}
    assert len(seeds) == 4 * 49, 'no two (seed, episode) pairs share a seed'
    assert episode_seed(0, 1) != episode_seed(1, 0) and episode_seed(5, 3) == episode_seed(5, 3)


def test_episodes_reproduce_gymnasium():
    b = Bridge(Sim(env_id='InvertedPendulum-v5'), seed=9)
    env = gym.make('InvertedPendulum-v5')
    obs = b.start_episode()
    ref, _ = env.reset(seed=9)
    assert obs.tobytes() == ref.tobytes() and b.stamp_ns == 0
    ep, index = 0, 0
    for t in range(60):
        ctrl = np.array([math.sin(t)])
        tr = b.step(ctrl)
        ref2, r, term, trunc, _ = env.step(ctrl)
        assert tr['obs'].tobytes() == ref.tobytes() and tr['next_obs'].tobytes() == ref2.tobytes()
        assert (tr['reward'], tr['terminated'], tr['truncated'], tr['index']) == (r, term, trunc, index)
        index += 1
        ref = ref2
        if term or trunc:
            summary = b.episode_summary('env', term, trunc)
            assert summary['episode'] == ep and summary['end_index'] == index
            stamp = b.stamp_ns
            b.start_episode()
            assert b.stamp_ns == stamp + 40_000_000, 'the reset state gets its own later stamp'
            ep += 1
            ref, _ = env.reset(seed=episode_seed(9, ep))
            assert b.obs.tobytes() == ref.tobytes()
    assert ep >= 1


def test_plain_model_sim_and_joint_readers():
    sim = Sim(model_path=MODEL, control_period=0.02, max_episode_steps=2)
    obs = sim.reset(0)
    assert sim.joint_names == ['cart_slide', 'shoulder', 'elbow'] and not sim.has_base
    assert len(obs) == sim.model.nq + sim.model.nv
    _, _, _, trunc = sim.step(np.array([1.0, 1.0]))
    assert not trunc
    _, reward, term, trunc = sim.step(np.array([1.0, 1.0]))
    assert trunc and not term and reward == 0.0
    pos, vel, eff = sim.read_joints()
    np.testing.assert_allclose(eff, [20.0, 5.0, 0.0])  # ctrl x gear on the actuated joints
    with pytest.raises(S.SpecError, match='exactly one'):
        Sim(env_id='Hopper-v5', model_path=MODEL)


def test_floating_base_reader_matches_spec():
    sim = Sim(env_id='Ant-v5', env_kwargs={'include_cfrc_ext_in_observation': False})
    sim.reset(1)
    base = sim.read_base()
    qpos, qvel = S.free_joint_from_odom(base)
    np.testing.assert_array_equal(qpos, sim.data.qpos[:7])
    np.testing.assert_allclose(qvel, sim.data.qvel[:6], atol=1e-14)


def test_transition_message_roundtrip_and_refusals():
    session = new_session()
    assert 1 <= session < 2 ** 48 and session != new_session()
    m = pack_transition(np.arange(4.0), [0.5], 1.25, np.arange(4.0) + 1, True, False, 2, 17, 123, 680_000_000,
                        session)
    assert [d.label for d in m.layout.dim] == list(FIELDS)
    t = unpack_transition(m)
    assert t['obs'].tolist() == [0, 1, 2, 3] and t['next_obs'].tolist() == [1, 2, 3, 4]
    assert (t['reward'], t['terminated'], t['truncated'], t['episode'], t['step'], t['index'], t['stamp_ns'],
            t['session']) == (1.25, True, False, 2, 17, 123, 680_000_000, session)
    # a message from before the session segment (old bags): unpacks, session 0 = unknown
    old = pack_transition(np.arange(4.0), [0.5], 1.25, np.arange(4.0) + 1, True, False, 2, 17, 123, 680_000_000)
    old.layout.dim.pop()
    old.data = array.array('d', list(old.data)[:-1])
    assert unpack_transition(old)['session'] == 0 and unpack_transition(old)['index'] == 123

    def broken(edit):
        msg = pack_transition(np.arange(4.0), [0.5], 1.0, np.arange(4.0), False, False, 0, 0, 0, 0)
        edit(msg)
        with pytest.raises(TransitionError):
            unpack_transition(msg)

    broken(lambda msg: setattr(msg.layout.dim[0], 'label', 'observation'))
    broken(lambda msg: setattr(msg, 'data', array.array('d', list(msg.data)[:-1])))
    broken(lambda msg: msg.layout.dim.__setitem__(3, MultiArrayDimension(label='next_obs', size=3, stride=3)))
    broken(lambda msg: msg.data.__setitem__(10, 0.5))  # terminated must be 0 or 1
    broken(lambda msg: msg.data.__setitem__(0, math.nan))
    broken(lambda msg: msg.data.__setitem__(14, -1.0))  # index must be a non-negative integer
    broken(lambda msg: msg.data.__setitem__(16, 0.5))  # so must session
    with pytest.raises(TransitionError):
        unpack_transition(Float64MultiArray())


def test_ack_window_holds_for_the_slowest_live_consumer_and_forgets_dead_ones():
    from sim_bridge.flow import AckWindow
    w = AckWindow(window=10, timeout=2.0)
    assert not w.full(100, 0.0) and w.behind(100, 0.0) == 0  # no consumer: never hold
    # alive but nothing taken yet: holds `window` past the index it joined at, for `timeout` seconds at most
    j = AckWindow(window=10, timeout=2.0)
    assert j.on_ack('/trainer#1', '-1', 0.0, published=100) is None
    assert not j.full(100, 0.0) and j.behind(109, 0.0) == 9 and j.full(110, 0.5)
    j.on_ack('/trainer#1', '-1', 1.5, published=110)  # still nothing taken: the index it joined at stays
    assert j.behind(110, 1.9) == 10 and j.full(110, 2.0)
    assert not j.full(110, 2.1) and j.live(2.1) == 1  # its first transition never came: no longer holds
    w.on_ack('/trainer#1', '-1', 0.0)
    w.on_ack('/trainer#1', '95', 0.0)
    w.on_ack('/recorder#2', '80', 0.0)
    assert w.behind(100, 0.5) == 20 and w.full(100, 0.5)  # the slowest one counts
    w.on_ack('/recorder#2', '99', 1.0)
    assert w.behind(100, 1.0) == 5 and not w.full(100, 1.0)
    # a consumer heard from no more for `timeout` stops holding, and is reported once
    assert w.full(200, 2.5) and w.expired == ['/trainer#1']  # 2.5 s silent: gone; the recorder still holds
    assert not w.full(200, 3.5) and w.expired == ['/trainer#1', '/recorder#2']
    # bad acknowledgements change nothing and say why
    assert 'integer' in w.on_ack('/x#3', 'ten', 3.0) and 'negative' in w.on_ack('/x#3', '-5', 3.0)
    assert 'empty' in w.on_ack('', '5', 3.0) and w.consumers == {}
    w.on_ack('/t#4', '5', 4.0)
    w.forget()  # no acknowledging publisher matched any more: stop waiting at once
    assert not w.full(200, 4.0) and w.expired[-1] == '/t#4'
    w0 = AckWindow(0, 1.0)
    w0.on_ack('/t#1', '0', 0.0)
    assert not w0.full(10 ** 6, 0.0)  # window 0: flow control off
    with pytest.raises(ValueError):
        AckWindow(-1, 1.0)
    with pytest.raises(ValueError):
        AckWindow(5, 0.0)
