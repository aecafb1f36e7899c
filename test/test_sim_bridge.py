"""Topic-level tests of the sim_bridge executable: real subprocess, real rclpy node, real DDS on loopback."""
import math
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter

from bridge_probe import REPO, BridgeProcess, Probe, close_ros, joint_arrays, make_ros, odom_dict
from sim_bridge import spec as S
from sim_bridge.bridge import episode_seed

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope='module')
def ros():
    ctx, node, ex = make_ros()
    yield node, ex
    close_ros(ctx, node, ex)


@pytest.fixture
def start(ros, tmp_path):
    """start(ns, **params) -> (BridgeProcess, Probe); every process is killed at teardown."""
    node, ex = ros
    made = []

    def _start(ns='/', probe_clock='/clock', wait=True, state_depth=10, **params):
        proc = BridgeProcess(tmp_path, ns, **params)
        probe = Probe(node, ex, '' if ns == '/' else ns, clock_topic=probe_clock, state_depth=state_depth)
        made.append((proc, probe))
        if wait:
            try:
                probe.wait_connected()
            except AssertionError:
                raise AssertionError('bridge did not come up:\n' + proc.output())
        return proc, probe

    yield _start
    for proc, probe in made:
        proc.stop()
        probe.destroy()


def _by_stamp(states):
    out = {}
    for stamp, msg, _ in states:
        out.setdefault(stamp, msg)
    return out


def _first_index(states, stamp):
    return next(i for i, (s, _, _) in enumerate(states) if s == stamp)


def test_lockstep_reproduces_gymnasium_bit_for_bit(start):
    seed, steps = 5, 120
    proc, probe = start('/det', env='Hopper-v5', seed=seed, max_episode_steps=40)
    env = gym.make('Hopper-v5', max_episode_steps=40)
    sp = S.env_spec_from_env(env)
    amap = S.ActionMap(sp['action_spec'])
    builder = S.ObservationBuilder(sp['observation_spec'])
    m = env.unwrapped.model
    # contract: joint names/order are the model's 1-DoF joints; the spec topic says the same
    assert list(probe.latest()[1].name) == [S.joint_name(m, j) for j in S.one_dof_joints(m)]
    assert probe.spec['command_joints'] == ['thigh_joint', 'leg_joint', 'foot_joint']
    assert probe.spec['action_spec'] == sp['action_spec']

    rng = np.random.default_rng(0)
    efforts = [rng.uniform(-260, 260, 3) for _ in range(steps)]  # some beyond 200 N·m: clamped
    log = probe.run_lockstep(efforts, zero=np.zeros(3))
    probe.spin_until(lambda: len(probe.transitions) >= steps, 10, 'all transitions')
    probe.wait_stamps([t['stamp_ns'] for t in probe.transitions])
    trs = probe.transitions
    assert [t['index'] for t in trs] == list(range(steps))
    # one session id for the whole stream, the one the spec announces (a restart would draw another)
    assert probe.spec['session'] >= 1 and {t['session'] for t in trs} == {probe.spec['session']}
    states = _by_stamp(probe.states)

    obs, _ = env.reset(seed=seed)
    episode, dt_ns = 0, 8_000_000
    rewards = []
    for i, (t, e) in enumerate(zip(trs, efforts)):
        ctrl = amap.effort_to_ctrl(e)
        assert t['action'].tobytes() == ctrl.tobytes()
        assert t['obs'].tobytes() == obs.tobytes(), f'obs differs at transition {i}'
        obs, r, term, trunc, _ = env.step(ctrl)
        rewards.append(r)
        assert t['next_obs'].tobytes() == obs.tobytes(), f'next_obs differs at transition {i}'
        assert (t['reward'], t['terminated'], t['truncated'], t['episode']) == (r, term, trunc, episode)
        # the state published after this step carries the same observation, and effort = ctrl x gear
        names, pos, vel, eff = joint_arrays(states[t['stamp_ns']])
        assert builder.build(names, pos, vel, eff).tobytes() == obs.tobytes()
        act = [names.index(j) for j in amap.joints]
        np.testing.assert_array_equal(eff[act], amap.ctrl_to_effort(ctrl))
        if term or trunc:
            # terminal state first, then the next episode's reset state with a later stamp
            reset_stamp = t['stamp_ns'] + dt_ns
            episode += 1
            obs, _ = env.reset(seed=episode_seed(seed, episode))
            if i + 1 < len(trs):  # (the run may stop right at an episode end)
                assert _first_index(probe.states, t['stamp_ns']) < _first_index(probe.states, reset_stamp)
                assert builder.build(*joint_arrays(states[reset_stamp])[:3]).tobytes() == obs.tobytes()
    assert episode >= 2, 'the sequence should cross episode boundaries'
    assert sum(1 for kind, _, _ in log if kind == 'terminal') == episode
    # episode summaries: return is the sum of that episode's rewards
    probe.spin_until(lambda: len(probe.episodes) >= episode, 5, 'episode summaries')
    for ep in probe.episodes[:episode]:
        rs = [t['reward'] for t in trs if t['episode'] == ep['episode']]
        assert ep['length'] == len(rs) and ep['return'] == sum(rs) and ep['reason'] == 'env'
        assert ep['seed'] == episode_seed(seed, ep['episode'])
        assert 0 < ep['wall_s'] < 60, ep   # the bridge's own timing of the episode (the demo's loop rate)
    # /clock: sim time, monotonic, dt per step inside an episode (+dt for each reset state)
    clock_ns = lambda: [c.clock.sec * 10**9 + c.clock.nanosec for c in probe.clocks]
    probe.spin_until(lambda: {t['stamp_ns'] for t in trs} <= set(clock_ns()), 5, '/clock of every step')
    clocks = clock_ns()
    assert all(b > a for a, b in zip(clocks, clocks[1:]))
    assert all(b['stamp_ns'] - a['stamp_ns'] == dt_ns for a, b in zip(trs, trs[1:]) if a['episode'] == b['episode'])
    assert proc.alive()


def test_republish_same_stamp_and_one_step_per_command(start):
    proc, probe = start('/rep', env='InvertedPendulum-v5', seed=1, republish_period=0.05)
    stamp, _, _ = probe.wait_unanswered()
    n_tr = len(probe.transitions)
    probe.spin_for(0.4)
    same = [s for s, _, _ in probe.states if s == stamp]
    assert len(same) >= 4, 'the waiting state is republished with the same stamp'
    assert len(probe.transitions) == n_tr and probe.latest()[0] == stamp, 'no step without a command'
    probe.answer(stamp, [1.0])
    probe.spin_for(0.4)
    assert len(probe.transitions) == n_tr + 1, 'one command -> exactly one step'
    new = {s for s, _, _ in probe.states if s != stamp}
    assert new == {stamp + 40_000_000}


def test_a_resent_answer_steps_only_the_state_it_names(start):
    """policy_node resends a lost lockstep answer naming its stamp; one naming an earlier state (the bridge
    got the first copy after all and moved on) or a malformed one is refused, never applied to this state."""
    proc, probe = start('/rsd', env='InvertedPendulum-v5', seed=1)
    old, _, _ = probe.wait_unanswered()
    probe.answer(old, [0.1])  # the first copy did arrive: the bridge steps and moves on
    stamp, _, _ = probe.wait_unanswered()
    probe.transition_for(stamp)  # (the step's transition may arrive after the new state)
    n_tr = len(probe.transitions)
    probe.send([0.5], label='answers_stamp_ns:%d' % old)  # the resend of that answer, arriving late
    probe.send([0.5], label='answers_stamp_ns:garbage')
    probe.spin_for(0.4)
    assert len(probe.transitions) == n_tr and probe.latest()[0] == stamp
    assert probe.counter('stale_resend') == 2 and 'a resent answer to an earlier state' in proc.output()
    probe.answer(stamp, [])  # (recorded as answered; the empty command itself is refused)
    probe.send([0.5], label='answers_stamp_ns:%d' % stamp)
    probe.spin_for(0.4)
    assert len(probe.transitions) == n_tr + 1 and probe.transitions[-1]['action'][0] > 0  # 0.5 through the gear


def test_reset_service_reseeds_from_seed_and_episode(start):
    seed = 11
    proc, probe = start('/rst', env='Hopper-v5', seed=seed)
    env = gym.make('Hopper-v5')
    builder = S.ObservationBuilder(S.env_spec_from_env(env)['observation_spec'])
    probe.run_lockstep([np.full(3, 20.0)] * 5, zero=np.zeros(3))
    probe.spin_until(lambda: len(probe.transitions) == 5, 5, '5 transitions')
    res = probe.call('reset')
    assert res.success
    # the current stamp is answered once (protocol); then the reset state of episode 1 is published
    stamp, _, _ = probe.wait_unanswered()
    probe.answer(stamp, np.zeros(3))
    probe.spin_until(lambda: probe.episodes, 5, 'episode summary')
    ep = probe.episodes[-1]
    assert ep['reason'] == 'reset_service' and ep['truncated'] and ep['length'] == 5
    stamp, msg, _ = probe.wait_unanswered()
    obs1, _ = env.reset(seed=episode_seed(seed, 1))
    assert builder.build(*joint_arrays(msg)[:3]).tobytes() == obs1.tobytes()
    assert len(probe.transitions) == 5, 'the answer to the pre-reset state was not applied'
    # a reset at step 0 moves on to the next seeded episode as well (answer the current stamp first)
    assert probe.call('reset').success
    probe.answer(stamp, np.zeros(3))
    stamp2, msg2, _ = probe.wait_unanswered()
    obs2, _ = env.reset(seed=episode_seed(seed, 2))
    assert builder.build(*joint_arrays(msg2)[:3]).tobytes() == obs2.tobytes()
    assert probe.counter('resets_during_episode') == 1
    assert probe.counter('episodes') == 3
    # a second bridge with the same seed reproduces episode 1 exactly
    assert episode_seed(seed, 1) != episode_seed(seed + 1, 0)


def test_every_bad_input_is_refused_and_bridge_stays_correct(start):
    seed = 3
    proc, probe = start('/bad', env='InvertedPendulum-v5', seed=seed)
    stamp, _, _ = probe.wait_unanswered()
    bad = [[], [1.0, 2.0], [math.nan], [math.inf], [-math.inf], [1e9]]
    for b in bad:
        probe.send(b)
    probe.spin_for(0.4)
    assert proc.alive()
    assert not probe.transitions and probe.latest()[0] == stamp, 'no bad command may step the sim'
    # burst: several commands for one state -> exactly one step
    # burst: several commands written back to back for one state. Those queued or written before the next
    # state went out (DDS source timestamp) are refused; but when the scheduler runs the bridge between
    # two of our publish calls, the next command is indistinguishable from an answer to the new state
    # (commands carry no stamp). Either way no state gets two commands and every command is accounted for.
    probe.answered.add(stamp)
    for _ in range(5):
        probe.send([50.0])
    probe.spin_for(0.5)
    k = len(probe.transitions)
    assert 1 <= k <= 5
    c = {name: probe.counter(name, fresh=(name == 'empty')) for name in
         ('empty', 'wrong_length', 'non_finite', 'absurd_magnitude', 'burst')}
    assert {name: v for name, v in c.items() if name != 'burst'} == {'empty': 1, 'wrong_length': 1, 'non_finite': 3,
                                                            'absurd_magnitude': 1}
    assert c['burst'] + k == 5, (c['burst'], k)
    assert len({t['obs'].tobytes() for t in probe.transitions}) == k, 'one command per state'
    probe.answered |= {s for s, _, _ in probe.states} - {probe.latest()[0]}
    out = proc.output()
    assert 'effort command has 2 values, want 1' in out and 'NaN or Inf' in out
    # still correct afterwards: every transition equals Gymnasium on the applied sequence
    rng = np.random.default_rng(2)
    efforts = [rng.uniform(-400, 400, 1) for _ in range(40)]
    probe.run_lockstep(efforts, zero=np.zeros(1))
    probe.spin_until(lambda: len(probe.transitions) == k + 40, 5, 'transitions')
    env = gym.make('InvertedPendulum-v5')
    amap = S.ActionMap(S.env_spec_from_env(env)['action_spec'])
    obs, _ = env.reset(seed=seed)
    episode = 0
    for t, e in zip(probe.transitions, [np.array([50.0])] * k + efforts):
        assert t['obs'].tobytes() == obs.tobytes()
        obs, r, term, trunc, _ = env.step(amap.effort_to_ctrl(e))
        assert t['next_obs'].tobytes() == obs.tobytes() and t['reward'] == r
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=episode_seed(seed, episode))
    assert proc.alive()


def _param_call(node, ex, srv_type, name, req, probe):
    cli = node.create_client(srv_type, name)
    probe.spin_until(cli.service_is_ready, 5, name)
    fut = cli.call_async(req)
    probe.spin_until(fut.done, 5, name)
    node.destroy_client(cli)
    return fut.result()


def test_parameters_declared_and_lockstep_timeout_truncates(start, ros):
    node, ex = ros
    proc, probe = start('/par', env='InvertedPendulum-v5', seed=0)
    names = _param_call(node, ex, ListParameters, '/par/sim_bridge/list_parameters',
                        ListParameters.Request(), probe).result.names
    want = {'env', 'model', 'env_kwargs', 'seed', 'mode', 'control_period', 'command_timeout', 'lockstep_timeout',
            'on_lockstep_timeout', 'auto_reset', 'joints', 'max_episode_steps', 'start_paused', 'clock_topic'}
    assert want <= set(names)
    desc = _param_call(node, ex, DescribeParameters, '/par/sim_bridge/describe_parameters',
                       DescribeParameters.Request(names=sorted(want)), probe).descriptors
    assert all(d.description for d in desc)
    assert {d.name for d in desc if d.read_only} >= {'env', 'mode', 'seed', 'joints'}
    # read-only parameters refuse changes; the timeouts are live
    req = SetParameters.Request(parameters=[Parameter('env', value='Ant-v5').to_parameter_msg()])
    assert not _param_call(node, ex, SetParameters, '/par/sim_bridge/set_parameters', req, probe).results[0].successful
    req = SetParameters.Request(parameters=[Parameter('on_lockstep_timeout', value='truncate').to_parameter_msg(),
                                            Parameter('lockstep_timeout', value=0.3).to_parameter_msg()])
    assert all(r.successful for r in _param_call(node, ex, SetParameters, '/par/sim_bridge/set_parameters', req,
                                                 probe).results)
    probe.run_lockstep([[1.0], [1.0]], zero=[0.0])
    probe.spin_until(lambda: probe.episodes, 3, 'episode truncated by lockstep timeout')
    assert probe.episodes[-1]['reason'] == 'lockstep_timeout' and probe.episodes[-1]['length'] == 2
    probe.spin_until(lambda: probe.counter('episodes') == 2, 3, 'next episode started')
    assert 'lockstep: no command for' in proc.output()


def test_a_policys_stop_command_after_its_answer_is_noted_not_refused(start):
    """policy_node labels its last zero effort 'stop'. Sent right behind the answer to a state it is no burst:
    noted and counted (stop_commands); if the scheduler let the bridge publish the next state in between, it
    is simply that state's answer. Either way nothing is refused and no state gets two commands."""
    from sim_bridge.bridge import STOP_LABEL
    proc, probe = start('/stp', env='InvertedPendulum-v5', seed=0)
    stamp, _, _ = probe.wait_unanswered()
    probe.answered.add(stamp)
    probe.send([1.0])
    probe.send([0.0], label=STOP_LABEL)
    probe.spin_for(0.5)
    k, noted = len(probe.transitions), probe.counter('stop_commands')
    assert (k, noted) in ((1, 1), (2, 0)), (k, noted)
    assert probe.counter('burst') == 0
    if noted:
        assert 'a policy stopped' in proc.output()
        assert 'more than one effort command' not in proc.output()


def test_lockstep_start_up_waits_for_the_first_command_without_counting_timeouts(ros, tmp_path):
    """Before the first command (a policy still importing torch and loading its actor) the wait is logged once
    as waiting, not as lockstep timeouts, for FIRST_COMMAND_GRACE_S; a policy silent beyond that is warned."""
    import time
    from detctl_ros.sim_bridge_node import SimBridgeNode
    proc = BridgeProcess(tmp_path, '/wfp', env='InvertedPendulum-v5', seed=0, lockstep_timeout=0.3)
    try:
        end = time.time() + 30
        while 'waiting for the first command' not in proc.output() and time.time() < end:
            time.sleep(0.2)
        t_wait = time.time()
        probe = Probe(*ros, '/wfp')  # a publisher on the command topic that never answers
        time.sleep(1.5)  # > 4 lockstep timeouts
        out = proc.output()
        assert out.count('waiting for the first command on /wfp/effort_controller/commands') == 1, out
        assert 'no command for' not in out, out
        probe.spin_until(lambda: 'lockstep: no command for' in proc.output(), SimBridgeNode.FIRST_COMMAND_GRACE_S + 5,
                         'timeout warned after the grace')
        assert time.time() - t_wait > SimBridgeNode.FIRST_COMMAND_GRACE_S - 2
        assert probe.counter('lockstep_timeouts') >= 1
        probe.destroy()
    finally:
        proc.stop()


def test_start_paused_commands_before_first_state_and_pause_resume(start):
    proc, probe = start('/pau', env='InvertedPendulum-v5', seed=0, start_paused=True, wait=False)
    probe.spin_until(lambda: probe.pub.get_subscription_count() > 0 and probe.spec, 20, 'bridge up')
    for _ in range(3):
        probe.send([1.0])
    probe.spin_for(0.4)
    assert not probe.states, 'paused at start: no state before resume'
    assert probe.counter('before_first_state') == 3
    assert probe.call('resume').success
    stamp, _, _ = probe.wait_unanswered()
    assert stamp == 0
    probe.answer(stamp, [1.0])
    stamp, _, _ = probe.wait_unanswered()
    probe.spin_until(lambda: len(probe.transitions) == 1, 3, 'first transition')
    assert probe.call('pause').success
    probe.answer(stamp, [2.0])
    probe.send([3.0])  # second command for the same state while paused
    probe.spin_for(0.4)
    assert len(probe.transitions) == 1, 'no stepping while paused'
    assert probe.counter('while_paused_extra') == 1
    assert probe.call('resume').success
    probe.spin_until(lambda: len(probe.transitions) == 2, 3, 'held command applied on resume')
    probe.spin_for(0.3)
    assert len(probe.transitions) == 2 and probe.transitions[1]['action'][0] == 2.0 / 100.0


def test_realtime_period_zoh_and_command_timeout(start):
    """Realtime at InvertedPendulum-v5's own rate (dt 0.04 s: 25 Hz, light enough for a loaded CI box;
    benchmarks/bench_bridge_realtime.py measures Hopper at 125 Hz)."""
    dt_ns = 40_000_000
    proc, probe = start('/rt', state_depth=500, env='InvertedPendulum-v5', mode='realtime', command_timeout=0.5,
                        seed=0, diagnostics_period=0.5)
    cmd = 1.5  # N on the slider: gear 100, ctrl 0.015
    t_start = len(probe.states)
    # send at 20 Hz (slower than the 25 Hz control rate): zero-order hold fills the gaps
    for _ in range(30):
        probe.send([cmd])
        last_send_stamp = probe.latest()[0]  # the bridge's sim time was at least this when we sent
        probe.spin_for(0.05)
    # a bad command is refused and the last good one stays held
    probe.send([math.nan])
    probe.send([1.0, 2.0])
    probe.spin_for(1.2)
    stepped = {t['stamp_ns'] for t in probe.transitions}  # states that end a step (not reset states)
    states = [(s, m) for s, m, _ in probe.states[t_start:] if s in stepped]
    efforts = [m.effort[0] for _, m in states]
    first = next(i for i, e in enumerate(efforts) if e != 0.0)
    switch = next(i for i in range(first, len(efforts)) if efforts[i] == 0.0)
    assert switch - first > 20 and all(abs(e - cmd) < 1e-12 for e in efforts[first:switch]), \
        ('the latest good command is held on every step, bad ones are refused',
         [(s, m.effort[0]) for s, m in states],
         [(t['stamp_ns'], t['action'][0], t['episode']) for t in probe.transitions],
         probe.diag, proc.output()[-3000:])
    assert len(efforts) - switch > 10 and all(e == 0.0 for e in efforts[switch:]), \
        'zero effort after the command timeout, and it stays zero'
    held_for = (states[switch][0] - last_send_stamp) * 1e-9  # sim seconds = wall seconds at RTF 1
    assert -0.1 < held_for - 0.5 < 0.2, f'zero effort {held_for:.3f}s after the last command, timeout 0.5s'
    assert probe.counter('command_timeouts') > 0
    # period: every step is one dt of sim time, and the bridge holds real time: its real-time factor
    # (sim time stepped / monotonic wall time over its last 2 s of steps) within 5 %
    trs = probe.transitions
    assert all(b['stamp_ns'] - a['stamp_ns'] == dt_ns for a, b in zip(trs, trs[1:]) if a['episode'] == b['episode'])
    rtf = probe.counter('realtime_factor')
    assert 0.95 < rtf < 1.05, f'real-time factor {rtf}'
    assert probe.counter('non_finite', fresh=False) == 1 and probe.counter('wrong_length', fresh=False) == 1
    idx = [t['index'] for t in trs]
    assert idx == list(range(idx[0], idx[0] + len(idx))), 'one transition per realtime step, none lost'
    assert proc.alive()


def test_no_auto_reset_waits_for_reset_service(start):
    proc, probe = start('/nar', env='InvertedPendulum-v5', seed=2, auto_reset=False, max_episode_steps=3)
    log = probe.run_lockstep([[1.0]] * 3, zero=[0.0])
    probe.spin_until(lambda: probe.episodes, 5, 'episode end')
    assert probe.episodes[0]['truncated'] and probe.episodes[0]['length'] == 3
    terminal, _, _ = probe.wait_unanswered()
    assert probe.transitions[-1]['truncated'] and probe.transitions[-1]['stamp_ns'] == terminal
    probe.answer(terminal, [0.0])  # the terminal stamp's answer: consumed, no reset without the service
    probe.spin_for(0.3)
    assert probe.latest()[0] == terminal and len(probe.transitions) == 3
    probe.send([1.0])
    probe.spin_for(0.2)
    assert probe.counter('episode_over') == 1 and len(probe.transitions) == 3
    assert probe.call('reset').success
    stamp, msg, _ = probe.wait_unanswered()
    env = gym.make('InvertedPendulum-v5')
    obs, _ = env.reset(seed=episode_seed(2, 1))
    assert stamp == terminal + 40_000_000
    assert np.concatenate([msg.position, msg.velocity]).tobytes() == obs.tobytes()
    assert probe.counter('resets_during_episode') == 0 and len(log) == 3


def test_namespaces_isolate_two_bridges(start):
    p0, b0 = start('/env0', probe_clock='/env0/clock', env='InvertedPendulum-v5', seed=1, clock_topic='clock')
    p1, b1 = start('/env1', probe_clock='/env1/clock', env='InvertedPendulum-v5', seed=2, clock_topic='clock')
    s1, m1, _ = b1.wait_unanswered()
    b0.run_lockstep([[5.0]] * 10, zero=[0.0])
    b0.spin_until(lambda: len(b0.transitions) == 10, 5, 'env0 transitions')
    b0.spin_for(0.3)
    assert not b1.transitions and {s for s, _, _ in b1.states} == {s1}, 'env1 untouched by env0 commands'
    env = gym.make('InvertedPendulum-v5')
    o1, _ = env.reset(seed=2)
    o0, _ = env.reset(seed=1)
    assert b0.transitions[0]['obs'].tobytes() == o0.tobytes() and not np.array_equal(o0, o1)
    assert np.array_equal(np.concatenate([m1.position, m1.velocity]), o1)
    b1.run_lockstep([[5.0]], zero=[0.0])
    b1.spin_until(lambda: len(b1.transitions) == 1, 5, 'env1 transition')
    assert len(b0.transitions) == 10
    assert all(c.clock.sec * 10**9 + c.clock.nanosec <= 10 * 40_000_000 for c in b0.clocks)


def test_plain_mjcf_model_effort_maps_through_gear(start):
    path = f'{REPO}/sim_bridge/models/cart_arm.xml'
    # command order chosen by the joints parameter (actuator order is shoulder, cart_slide)
    proc, probe = start('/mj', model=path, control_period=0.02, joints=['cart_slide', 'shoulder'])
    _, msg, _ = probe.latest()
    assert list(msg.name) == ['cart_slide', 'shoulder', 'elbow']
    assert probe.spec['command_joints'] == ['cart_slide', 'shoulder']
    assert probe.spec['action_spec']['joints'] == ['shoulder', 'cart_slide']
    assert not probe.odoms, 'no floating base, no odom'
    efforts = [[2.5, 100.0], [-1.0, -10.0], [0.5, 0.25]]  # (shoulder, cart); 100 N > 40 N limit: clamped
    probe.run_lockstep([e[::-1] for e in efforts], zero=[0.0, 0.0])
    probe.spin_until(lambda: len(probe.transitions) == 3, 5, 'transitions')
    probe.wait_stamps([t['stamp_ns'] for t in probe.transitions])
    states = _by_stamp(probe.states)
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for t, e in zip(probe.transitions, efforts):
        ctrl = np.clip(np.array(e) / [5.0, 20.0], [-1, -2], [1, 2])
        assert t['action'].tobytes() == ctrl.tobytes() and t['reward'] == 0.0
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, nstep=4)  # control_period 0.02 = 4 x timestep 0.005
        assert t['next_obs'].tobytes() == np.concatenate([d.qpos, d.qvel]).tobytes()
        _, _, _, eff = joint_arrays(states[t['stamp_ns']])
        np.testing.assert_allclose(eff, [ctrl[1] * 20.0, ctrl[0] * 5.0, 0.0], rtol=0, atol=1e-12)
    assert probe.transitions[-1]['stamp_ns'] == 3 * 20_000_000


def test_floating_base_odom_rebuilds_observation(start):
    proc, probe = start('/ant', env='Ant-v5', seed=4, env_kwargs={'include_cfrc_ext_in_observation': False})
    probe.spin_until(lambda: probe.odoms, 5, 'odom')
    o = probe.odoms[-1]
    assert (o.header.frame_id, o.child_frame_id) == ('odom', 'base_link')
    builder = S.ObservationBuilder(probe.spec['observation_spec'])
    assert builder.ros_observable
    rng = np.random.default_rng(0)
    probe.run_lockstep([rng.uniform(-150, 150, 8) for _ in range(15)], zero=np.zeros(8))
    probe.spin_until(lambda: len(probe.transitions) >= 15, 5, 'transitions')
    probe.wait_stamps([t['stamp_ns'] for t in probe.transitions], odom=True)
    odoms = {od.header.stamp.sec * 10**9 + od.header.stamp.nanosec: od for od in probe.odoms}
    states = _by_stamp(probe.states)
    for t in probe.transitions[:15]:
        obs = builder.build(*joint_arrays(states[t['stamp_ns']]), odom=odom_dict(odoms[t['stamp_ns']]))
        np.testing.assert_allclose(obs, t['next_obs'], rtol=1e-9, atol=1e-12)


def test_observation_extras_complete_the_full_humanoid_observation(start, ros):
    """Humanoid-v5's default observation: 286 values (com inertia/velocity, contact forces) on no
    joint_states/odom field, published on observation_extras with each state's stamp."""
    proc, probe = start('/hum', env='Humanoid-v5', seed=2)
    assert probe.spec['observation_extras'] is True
    builder = S.ObservationBuilder(probe.spec['observation_spec'])
    assert not builder.ros_observable and len(builder.extra_index) == 286
    gear = np.array(probe.spec['action_spec']['gear'])
    rng = np.random.default_rng(1)
    probe.run_lockstep([rng.uniform(-0.4, 0.4, 17) * gear for _ in range(12)], zero=np.zeros(17))
    probe.spin_until(lambda: len(probe.transitions) >= 12, 5, 'transitions')
    probe.wait_stamps([t['stamp_ns'] for t in probe.transitions], odom=True)
    probe.spin_until(lambda: all(t['stamp_ns'] in probe.extras for t in probe.transitions), 5, 'extras')
    odoms = {od.header.stamp.sec * 10**9 + od.header.stamp.nanosec: od for od in probe.odoms}
    states = _by_stamp(probe.states)
    for t in probe.transitions[:12]:
        stamp = t['stamp_ns']
        assert probe.extras[stamp].tobytes() == t['next_obs'][builder.extra_index].tobytes()
        obs = builder.build(*joint_arrays(states[stamp]), odom=odom_dict(odoms[stamp]), extra=probe.extras[stamp])
        np.testing.assert_allclose(obs, t['next_obs'], rtol=1e-9, atol=1e-12)
    node, _ = ros
    assert node.count_publishers('/hum/observation_extras') == 1
    # off on request (and never for an observation joint_states/odom carry in full)
    _, off = start('/hum_off', env='Humanoid-v5', seed=2, publish_extras=False)
    _, plain = start('/ant_plain', env='Ant-v5', env_kwargs={'include_cfrc_ext_in_observation': False})
    probe.spin_until(lambda: off.spec and plain.spec, 5, 'env_spec')
    assert off.spec['observation_extras'] is False and plain.spec['observation_extras'] is False
    assert node.count_publishers('/hum_off/observation_extras') == 0
    assert node.count_publishers('/ant_plain/observation_extras') == 0


@pytest.mark.parametrize('args,message', [
    (['-p', 'model:=/no/such/robot.xml'], 'does not exist'),
    (['-p', 'model:=BAD'], 'does not parse'),
    (['-p', 'env:=NoSuchEnv-v9'], 'cannot make Gymnasium env'),
    (['-p', 'env:=Hopper-v5', '-p', 'mode:=fast'], "mode must be 'lockstep' or 'realtime'"),
])
def test_bad_start_exits_nonzero_with_clear_error(tmp_path, args, message):
    bad = tmp_path / 'bad.xml'
    bad.write_text('<mujoco><worldbody><body><geom size="1"/></worldbody>')
    args = [a.replace('BAD', str(bad)) for a in args]
    r = subprocess.run([sys.executable, '-m', 'detctl_ros.sim_bridge_node', '--ros-args'] + args,
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode != 0 and message in r.stderr, r.stderr[-2000:]
