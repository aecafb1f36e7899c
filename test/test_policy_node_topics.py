"""policy_node over real topics, without the bridge: the test's rclpy probe plays the robot.

Real `policy_node` processes, real DDS on loopback, a real (briefly trained) Hopper checkpoint. Checks:
actions by joint name (bytes equal to the in-process actor, i.e. across processes), every bad-input class,
watchdog timing, lifecycle services, refused hot reloads, ONNX backend tolerance, zero effort on SIGTERM.
"""
import os
import shutil
import signal
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from lifecycle_msgs.msg import Transition

from policy_node_harness import SEC, Probe, Proc, announce_publisher, ckpt_for

torch.set_num_threads(1)
WATCHDOG, PERIOD = 1.0, 0.05
# The probe plays a robot, towards which the node soft-starts by default (efforts ramp from zero over ramp_s);
# these tests check the actor's exact bytes, so no ramp (test_safety_topics.py tests the ramp)
EXACT = {'soft_start': 'never'}


@pytest.fixture(scope='module')
def ckpt(tmp_path_factory):
    return ckpt_for(tmp_path_factory, 'Hopper-v5')


@pytest.fixture(scope='module')
def reference(ckpt):
    """What the node must publish, computed in this process from the same checkpoint."""
    from policies.actor import load_actor
    from sim_bridge.spec import ActionMap
    actor = load_actor(ckpt)
    amap = ActionMap(actor.manifest['action_spec'])
    env = gym.make('Hopper-v5')
    obs, _ = env.reset(seed=11)
    u = env.unwrapped
    names = ['rootx', 'rootz', 'rooty', 'thigh_joint', 'leg_joint', 'foot_joint']
    pos, vel = u.data.qpos.copy(), u.data.qvel.copy()
    effort = np.clip(amap.ctrl_to_effort(actor.act(obs)), amap.effort_lo, amap.effort_hi)
    return {'actor': actor, 'names': names, 'pos': pos, 'vel': vel, 'effort': effort}


@pytest.fixture(scope='module')
def served(ckpt, tmp_path_factory):
    logs = str(tmp_path_factory.mktemp('logs'))
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'watchdog_timeout': WATCHDOG, 'watchdog_period': PERIOD,
                                'diagnostics_period': 0.25, 'log_throttle': 0.2}, logs)
    probe = Probe()
    probe.wait_for_node()
    assert probe.spin_until(lambda: probe.state() == 'active', 20)
    yield proc, probe
    probe.close()
    proc.stop(signal.SIGKILL)


def test_bad_checkpoint_at_start_exits_with_a_clear_error(tmp_path):
    bad = tmp_path / 'not-a-checkpoint'
    bad.mkdir()
    (bad / 'manifest.json').write_text('{"format": "something else"}')
    proc = Proc('policy_node', {**EXACT, 'checkpoint': str(bad)}, str(tmp_path))
    assert proc.p.wait(60) == 2
    assert 'configure failed' in proc.text() and 'not a detctl-checkpoint manifest' in proc.text()


def test_actions_by_name_equal_in_process_bytes(served, reference):
    proc, probe = served
    r = reference
    first = probe.send_state(1 * SEC, r['names'], r['pos'], r['vel'])
    assert first is not None and first.tobytes() == r['effort'].tobytes()
    # shuffled names with an extra joint: identical bytes
    p = [4, 0, 5, 2, 1, 3]
    cmd = probe.send_state(2 * SEC, [r['names'][i] for i in p] + ['pan'], np.append(r['pos'][p], 0.3),
                           np.append(r['vel'][p], 0.0))
    assert cmd.tobytes() == r['effort'].tobytes()
    # a republished stamp is not answered twice
    assert probe.send_state(2 * SEC, r['names'], r['pos'], r['vel'], timeout=0.5) is None


def test_a_state_still_republished_long_after_its_answer_gets_the_same_answer_again(served, reference):
    """The lockstep bridge republishes a state until it gets an answer. One republished while the answer
    may still be on its way is not answered twice; one republished `lockstep_resend` (0.5 s) after it means
    the answer was lost (published before the bridge's subscription matched): the same command goes again,
    naming the stamp it answers, so the bridge cannot take it for the answer to a later state."""
    proc, probe = served
    r = reference
    stamp = 5 * SEC  # between the stamps of the tests before and after (the module shares one node)
    first = probe.send_state(stamp, r['names'], r['pos'], r['vel'])
    t_first = probe.commands[-1][0]
    assert first.tobytes() == r['effort'].tobytes() and probe.command_labels[-1] == []
    assert probe.send_state(stamp, r['names'], r['pos'], r['vel'], timeout=0.2) is None  # too soon
    probe.spin_for(max(0.0, t_first + 0.7 - time.monotonic()))
    again = probe.send_state(stamp, r['names'], r['pos'] + 1.0, r['vel'])  # values ignored: a repeat
    assert again is not None and again.tobytes() == first.tobytes()
    assert probe.command_labels[-1] == ['answers_stamp_ns:%d' % stamp]
    assert probe.spin_until(lambda: probe.diag.get('resends') == '1', 3), probe.diag
    assert 'sent it again' in proc.text()


def test_every_bad_input_is_safe_logged_counted(served, reference):
    proc, probe = served
    r = reference
    names, pos, vel = r['names'], r['pos'], r['vel']
    nan, inf = pos.copy(), vel.copy()
    nan[3], inf[1] = np.nan, -np.inf
    cases = [
        ('missing_joint', names[:-1], pos[:-1], vel[:-1]),
        ('duplicate_name', names + ['rootz'], np.append(pos, 1.0), np.append(vel, 0.0)),
        ('length_mismatch', names, pos[:4], vel),
        ('non_finite', names, nan, vel),
        ('non_finite', names, pos, inf),
    ]
    stamp = 10 * SEC
    for reason, n, p, v in cases:
        time.sleep(0.25)  # past the log throttle, so every reason gets its own line
        cmd = probe.send_state(stamp, n, p, v)
        assert cmd is not None and not cmd.any(), reason
        stamp += SEC
    cmd = probe.send_state(3 * SEC, names, pos, vel)  # older than the last answered stamp
    assert cmd is not None and not cmd.any()
    assert proc.alive()
    good = probe.send_state(stamp, names, pos, vel)
    assert good.tobytes() == r['effort'].tobytes()  # serves correctly once good data returns
    log = proc.text()
    for reason in ('missing_joint', 'duplicate_name', 'length_mismatch', 'non_finite', 'out_of_order'):
        assert 'rejected state [%s]' % reason in log, log
    assert probe.spin_until(lambda: probe.diag.get('rejected_non_finite') == '2'
                            and probe.diag.get('rejected_out_of_order') == '1', 3), probe.diag
    assert probe.diag['rejected_missing_joint'] == '1' and probe.diag['checkpoint'].startswith('final@')
    assert float(probe.diag['latency_p99_us']) > 0


def test_watchdog_zero_effort_within_timeout_plus_one_period(served, reference):
    proc, probe = served
    r = reference
    probe.send_state(100 * SEC, r['names'], r['pos'], r['vel'])
    t_last = time.monotonic()
    k = len(probe.commands)
    assert probe.spin_until(lambda: len(probe.commands) > k, 3)
    t_zero, cmd = probe.commands[k]
    assert not cmd.any()
    delay = t_zero - t_last
    # timeout + one check period, plus a little for loopback delivery on a busy 2-core machine
    assert WATCHDOG <= delay + 0.01 and delay <= WATCHDOG + PERIOD + 0.1, delay
    probe.spin_for(1.0)
    assert len(probe.commands) == k + 1  # once, then quiet until data returns
    cmd = probe.send_state(101 * SEC, r['names'], r['pos'], r['vel'])
    assert cmd.tobytes() == r['effort'].tobytes()


def test_lifecycle_transitions_via_standard_services(served, reference):
    proc, probe = served
    r = reference
    assert probe.state() == 'active'
    k = len(probe.commands)
    assert probe.transition(Transition.TRANSITION_DEACTIVATE)
    assert probe.spin_until(lambda: len(probe.commands) > k, 3) and not probe.commands[k][1].any()
    assert probe.state() == 'inactive'
    assert probe.send_state(200 * SEC, r['names'], r['pos'], r['vel'], timeout=0.5) is None  # not serving
    assert probe.transition(Transition.TRANSITION_CLEANUP) and probe.state() == 'unconfigured'
    assert probe.transition(Transition.TRANSITION_CONFIGURE) and probe.state() == 'inactive'
    assert probe.transition(Transition.TRANSITION_ACTIVATE) and probe.state() == 'active'
    cmd = probe.send_state(1 * SEC, r['names'], r['pos'], r['vel'])  # a restarted sim may start at t=0 again
    assert cmd.tobytes() == r['effort'].tobytes()


def test_bad_reload_refused_old_actor_keeps_serving(served, reference, ckpt, tmp_path):
    proc, probe = served
    r = reference
    res = probe.set_param('checkpoint', str(tmp_path / 'does-not-exist'))
    assert not res.successful and 'does not exist' in res.reason
    corrupt = str(tmp_path / 'corrupt')
    shutil.copytree(ckpt, corrupt)
    with open(os.path.join(corrupt, 'weights.safetensors'), 'r+b') as f:
        f.truncate(1000)
    res = probe.set_param('checkpoint', corrupt)  # manifest is fine: accepted, weights fail in background
    assert res.successful
    # (the refusal of does-not-exist above is also a 'refused ...' line: wait for this one's)
    assert probe.spin_until(lambda: probe.diag.get('last_reload', '').startswith('refused ' + corrupt), 10), probe.diag
    assert 'corrupt or truncated' in probe.diag['last_reload']
    assert 'hot reload (parameter) refused' in proc.text()
    assert probe.diag['checkpoint'].startswith('final@')
    cmd = probe.send_state(300 * SEC, r['names'], r['pos'], r['vel'])
    assert cmd.tobytes() == r['effort'].tobytes()


def test_same_bytes_in_other_processes_and_onnx_within_tolerance(served, reference, ckpt, tmp_path):
    from policies.export import export_onnx
    export_onnx(ckpt, os.path.join(ckpt, 'actor.onnx'))
    r = reference
    twin = Proc('policy_node', {**EXACT, 'checkpoint': ckpt}, str(tmp_path), name='twin',
                ros_args=['-r', '__ns:=/twin'])
    onnx = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'backend': 'onnx'}, str(tmp_path), name='onnx',
                ros_args=['-r', '__ns:=/onnx'])
    try:
        for ns, proc in (('/twin/', twin), ('/onnx/', onnx)):
            probe = Probe('probe_' + ns.strip('/'), node=ns + 'policy_node', ns=ns)
            try:
                probe.wait_for_node()
                assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
                cmd = probe.send_state(1 * SEC, r['names'], r['pos'], r['vel'])
                assert cmd is not None, proc.text()
                if ns == '/twin/':
                    assert cmd.tobytes() == r['effort'].tobytes()
                else:  # float32 rounding in another runtime: within 1e-6 of the action, times the gear
                    gear = np.asarray(r['actor'].manifest['action_spec']['gear'])
                    np.testing.assert_allclose(cmd, r['effort'], rtol=0, atol=1e-6 * gear.max())
            finally:
                probe.close()
    finally:
        twin.stop(signal.SIGKILL)
        onnx.stop(signal.SIGKILL)


def test_explore_mode_seeded_noise_and_follows_announcements(served, reference, ckpt, tmp_path):
    """explore: actor + N(0, sigma)*(high-low)/2, clipped, reproducible from the seed; a trainer's
    announcement (std_msgs/String path, latched) hot-reloads the actor."""
    from detctl_ros.policy_logic import EffortMapper, ExplorationNoise
    r = reference
    spec = r['actor'].manifest['action_spec']
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'mode': 'explore', 'explore_sigma': 0.3, 'explore_seed': 5,
                                'follow_topic': '/pn_test/new_policy', 'diagnostics_period': 0.25},
                str(tmp_path), name='explore', ros_args=['-r', '__ns:=/explore'])
    probe = Probe('probe_explore', node='/explore/policy_node', ns='/explore/')
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        noise = ExplorationNoise(spec['low'], spec['high'], 0.3, 0.3, 0, seed=5)
        mapper = EffortMapper(spec)
        a = r['actor'].act(np.concatenate([r['pos'][1:], np.clip(r['vel'], -10, 10)]))
        for k in range(3):
            cmd = probe.send_state((k + 1) * SEC, r['names'], r['pos'], r['vel'])
            assert cmd.tobytes() == mapper(noise(a)).tobytes()
            assert cmd.tobytes() != r['effort'].tobytes()
        # the trainer announces a new actor: followed (a copy of the same weights under another name)
        other = str(tmp_path / 'actor-42')
        shutil.copytree(ckpt, other)
        pub = announce_publisher(probe, '/pn_test/new_policy')
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 10)
        pub.publish(__import__('std_msgs.msg', fromlist=['String']).String(data=other))
        assert probe.spin_until(lambda: probe.diag.get('checkpoint_path') == other, 20), (probe.diag, proc.text())
        assert probe.diag['reloads'] == '1' and 'trainer announced' in proc.text()
        cmd = probe.send_state(10 * SEC, r['names'], r['pos'], r['vel'])  # noise stream continues across reloads
        assert cmd.tobytes() == mapper(noise(a)).tobytes()
    finally:
        probe.close()
        proc.stop(signal.SIGKILL)


def test_explore_without_checkpoint_serves_the_first_announcement_after_a_uniform_warmup(reference, ckpt, tmp_path):
    """A collector started before its trainer: no command (counted, logged) until a checkpoint is announced;
    then explore_warmup_steps uniform actions in the box, then actor + noise, all one seeded stream."""
    from std_msgs.msg import String

    from detctl_ros.policy_logic import EffortMapper, ExplorationNoise
    r = reference
    spec = r['actor'].manifest['action_spec']
    proc = Proc('policy_node', {**EXACT, 'mode': 'explore', 'explore_sigma': 0.2, 'explore_seed': 9,
                                'explore_warmup_steps': 2, 'follow_topic': '/pn_test0/new_policy',
                                'diagnostics_period': 0.25, 'log_throttle': 0.2}, str(tmp_path), name='explore0',
                ros_args=['-r', '__ns:=/explore0'])
    probe = Probe('probe_explore0', node='/explore0/policy_node', ns='/explore0/')
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        assert probe.send_state(1 * SEC, r['names'], r['pos'], r['vel'], timeout=0.5) is None
        assert probe.spin_until(lambda: probe.diag.get('rejected_no_checkpoint', '0') != '0', 10), probe.diag
        assert probe.diag['_message'] == 'waiting for the first announced checkpoint'
        assert 'waiting for the first one announced on /pn_test0/new_policy' in proc.text()
        pub = announce_publisher(probe, '/pn_test0/new_policy')
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 10)
        pub.publish(String(data=ckpt))
        assert probe.spin_until(lambda: probe.diag.get('checkpoint_path') == ckpt, 20), (probe.diag, proc.text())
        noise = ExplorationNoise(spec['low'], spec['high'], 0.2, 0.2, 0, seed=9, warmup_steps=2)
        mapper = EffortMapper(spec)
        a = r['actor'].act(np.concatenate([r['pos'][1:], np.clip(r['vel'], -10, 10)]))
        cmds = [probe.send_state((k + 2) * SEC, r['names'], r['pos'], r['vel']) for k in range(4)]
        want = [mapper(noise(a)) for _ in range(4)]
        assert [c.tobytes() for c in cmds] == [w.tobytes() for w in want]
        lo, hi = mapper(np.asarray(spec['low'], dtype=float)), mapper(np.asarray(spec['high'], dtype=float))
        assert all(((lo <= c) & (c <= hi)).all() for c in cmds)
        assert abs(cmds[0] - cmds[1]).max() > 1.0        # uniform over the box: far apart, not actor + 0.2 noise
    finally:
        probe.close()
        proc.stop(signal.SIGKILL)


def test_unknown_mode_fails_configure_with_a_clear_error(ckpt, tmp_path):
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'mode': 'lockstep'}, str(tmp_path))
    assert proc.p.wait(60) == 2
    assert "mode must be 'deterministic' or 'explore', got 'lockstep'" in proc.text()


def test_sigterm_publishes_zero_effort_and_exits_cleanly(served, reference):
    proc, probe = served
    r = reference
    assert probe.send_state(400 * SEC, r['names'], r['pos'], r['vel']).any()
    k = len(probe.commands)
    proc.p.send_signal(signal.SIGTERM)
    assert probe.spin_until(lambda: len(probe.commands) > k, 5)
    assert not probe.commands[-1][1].any()
    assert proc.p.wait(10) == 0


def test_a_lockstep_sim_gets_no_watchdog_zero_and_a_restarted_one_is_served_from_its_first_stamp(ckpt, reference,
                                                                                                  tmp_path):
    """env_spec says lockstep: silence is the sim waiting (paused, holding for a consumer), so no watchdog
    zero, which it would take as an answer. A new env_spec session (the bridge restarted, stamps from 0
    again): its states are served, not refused as out of order."""
    import json
    from std_msgs.msg import String
    from detctl_ros.policy_node import ANNOUNCE_QOS
    r = reference
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'watchdog_timeout': 0.3, 'watchdog_period': 0.05,
                                'diagnostics_period': 0.25}, str(tmp_path))
    probe = Probe('probe_lockstep')
    spec = probe.node.create_publisher(String, 'env_spec', ANNOUNCE_QOS)
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20)
        spec.publish(String(data=json.dumps({'mode': 'lockstep', 'session': 1})))
        probe.spin_for(0.5)
        assert probe.send_state(50 * SEC, r['names'], r['pos'], r['vel']).tobytes() == r['effort'].tobytes()
        k = len(probe.commands)
        probe.spin_for(1.0)  # > watchdog_timeout of silence
        assert len(probe.commands) == k, 'a watchdog zero went to a lockstep sim'
        spec.publish(String(data=json.dumps({'mode': 'lockstep', 'session': 2})))
        assert probe.spin_until(lambda: 'the simulator restarted' in proc.text(), 5), proc.text()[-2000:]
        again = probe.send_state(1 * SEC, r['names'], r['pos'], r['vel'])
        assert again is not None and again.tobytes() == r['effort'].tobytes(), again
    finally:
        probe.close()
        proc.stop()


def test_no_answer_while_nobody_subscribes_and_the_stamp_is_answered_once_someone_does(ckpt, reference, tmp_path):
    """An answer published before any subscriber matched would be lost and its stamp spent (a lockstep
    bridge would then wait for ever): the node leaves the state unanswered until a subscriber is there."""
    from std_msgs.msg import Float64MultiArray
    from policy_node_harness import QOS
    r = reference
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'watchdog_timeout': 0.0, 'diagnostics_period': 0.25},
                str(tmp_path), ros_args=['-r', 'effort_controller/commands:=/nowhere'])
    probe = Probe('probe_unmatched')
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20)
        assert probe.send_state(7 * SEC, r['names'], r['pos'], r['vel'], timeout=0.5) is None  # (not ours either)
        assert probe.spin_until(lambda: int(probe.diag.get('unanswered_no_subscriber', 0)) >= 1, 5), probe.diag
        got = []
        sub = probe.node.create_subscription(Float64MultiArray, '/nowhere', lambda m: got.append(
            (list(m.data), [d.label for d in m.layout.dim])), QOS)
        assert probe.spin_until(lambda: sub.get_publisher_count() > 0, 10)
        probe.spin_for(0.5)  # the node's publisher matches us too
        probe.send_state(7 * SEC, r['names'], r['pos'], r['vel'], wait=False)  # the same stamp, republished
        assert probe.spin_until(lambda: got, 5), 'the unanswered stamp was spent'
        assert np.array(got[0][0]).tobytes() == r['effort'].tobytes()
        assert got[0][1] == [], 'a first answer, not a resend of one lost earlier'
        assert probe.spin_until(lambda: probe.diag.get('commands') == '1', 3), probe.diag
    finally:
        probe.close()
        proc.stop()


def test_an_actor_needing_observation_extras_on_a_robot_without_them_gets_zero_not_silence(tmp_path_factory,
                                                                                           tmp_path):
    """Humanoid's full observation needs observation_extras (a simulator's topic): on a robot that sends
    only joint_states + odom the node answers zero effort every watchdog_timeout (never leaves the controller
    on its last command), says why; with observation_extras:=false it refuses the actor at start."""
    from nav_msgs.msg import Odometry
    from sim_bridge import spec as S
    hum = ckpt_for(tmp_path_factory, 'Humanoid-v5')
    refused = Proc('policy_node', {**EXACT, 'checkpoint': hum, 'observation_extras': False}, str(tmp_path),
                   name='refused')
    assert refused.p.wait(60) == 2 and 'not observable on joint_states/odom' in refused.text(), refused.text()
    proc = Proc('policy_node', {**EXACT, 'checkpoint': hum, 'watchdog_timeout': 0.5, 'diagnostics_period': 0.25},
                str(tmp_path))
    probe = Probe()
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        m = gym.make('Humanoid-v5').unwrapped.model
        names = [S.joint_name(m, j) for j in S.one_dof_joints(m)]
        odom = Odometry()
        odom.pose.pose.orientation.w = 1.0
        t_end = time.monotonic() + 1.8
        k = 1
        while time.monotonic() < t_end:
            odom.header.stamp.sec, odom.header.stamp.nanosec = divmod(k * 20_000_000, SEC)
            probe.odom_pub.publish(odom)
            probe.send_state(k * 20_000_000, names, np.zeros(len(names)), np.zeros(len(names)), wait=False)
            probe.spin_for(0.05)
            k += 1
        assert probe.spin_until(lambda: int(probe.diag.get('rejected_missing_extras', 0)) >= 2, 5), probe.diag
        assert 2 <= len(probe.commands) <= 5 and all(not c.any() for _, c in probe.commands), probe.commands
        log = proc.text()
        assert 'needs 286 observation elements only a simulator publishes' in log
        assert 'waiting for /observation_extras: none received yet' in log
    finally:
        probe.close()
        proc.stop()


def test_states_wait_for_a_matched_env_spec_so_the_first_commands_use_the_simulators_order(ckpt, reference,
                                                                                           tmp_path):
    """A simulator's env_spec (its command order) can arrive seconds after its first states under load: the
    node leaves the states unanswered while a matched env_spec has not delivered, then commands in the
    announced order (before: the first commands went out in the checkpoint's order, wrong joints)."""
    import json
    from std_msgs.msg import String
    from detctl_ros.policy_node import ANNOUNCE_QOS
    r = reference
    ns = '/specwait'
    proc = Proc('policy_node', {**EXACT, 'checkpoint': ckpt, 'diagnostics_period': 0.25, 'watchdog_timeout': 0.0},
                str(tmp_path), ros_args=['-r', '__ns:=' + ns])
    probe = Probe('probe_specwait', node=ns + '/policy_node', ns=ns + '/')
    spec = probe.node.create_publisher(String, ns + '/env_spec', ANNOUNCE_QOS)  # matched, nothing sent yet
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20)
        assert probe.spin_until(lambda: spec.get_subscription_count() > 0, 10)
        assert probe.send_state(3 * SEC, r['names'], r['pos'], r['vel'], timeout=1.0) is None
        assert probe.spin_until(lambda: int(probe.diag.get('unanswered_awaiting_env_spec', 0)) >= 1, 5), probe.diag
        order = ['foot_joint', 'thigh_joint', 'leg_joint']
        spec.publish(String(data=json.dumps({'mode': 'lockstep', 'session': 5, 'command_joints': order,
                                             'action_spec': r['actor'].manifest['action_spec']})))
        assert probe.spin_until(lambda: 'announced order' in proc.text(), 5), proc.text()[-2000:]
        got = probe.send_state(3 * SEC, r['names'], r['pos'], r['vel'])  # the same state, republished
        assert got is not None and got.tobytes() == r['effort'][[2, 0, 1]].tobytes(), (got, r['effort'])
    finally:
        probe.close()
        proc.stop()


def test_package_uri_checkpoints_at_configure_and_on_hot_reload(ckpt, reference, tmp_path):
    """`package://detctl_ros/actors/Hopper-v5` (the shipped actor, installed under the package's share
    directory) serves at configure, is accepted as a hot reload, and a wrong package:// name is refused at the
    `ros2 param set` with the reason while the served actor goes on."""
    from detctl_ros.package_uri import resolve
    from policies.actor import load_actor
    from sim_bridge.spec import ActionMap
    r = reference
    shipped = load_actor(resolve('package://detctl_ros/actors/Hopper-v5'))
    amap = ActionMap(shipped.manifest['action_spec'])
    obs = np.concatenate([r['pos'][1:], r['vel']])  # Hopper-v5's observation of the reference state
    want = np.clip(amap.ctrl_to_effort(shipped.act(obs)), amap.effort_lo, amap.effort_hi)
    proc = Proc('policy_node', {**EXACT, 'checkpoint': 'package://detctl_ros/actors/Hopper-v5',
                                'diagnostics_period': 0.25}, str(tmp_path))
    probe = Probe('probe_package_uri')
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()[-2000:]
        assert probe.send_state(10 * SEC, r['names'], r['pos'], r['vel']).tobytes() == want.tobytes()
        res = probe.set_param('checkpoint', 'package://detctl_ros/actors/Walker2d-v5')
        assert not res.successful and 'no such path' in res.reason, res.reason
        res = probe.set_param('checkpoint', ckpt)  # away and back by package:// name
        assert res.successful
        assert probe.spin_until(lambda: probe.diag.get('checkpoint', '').startswith('final@'), 10), probe.diag
        assert probe.send_state(20 * SEC, r['names'], r['pos'], r['vel']).tobytes() == r['effort'].tobytes()
        assert probe.set_param('checkpoint', 'package://detctl_ros/actors/Hopper-v5').successful
        assert probe.spin_until(lambda: probe.diag.get('checkpoint', '').startswith('Hopper-v5@'), 10), probe.diag
        assert probe.send_state(30 * SEC, r['names'], r['pos'], r['vel']).tobytes() == want.tobytes()
    finally:
        probe.close()
        proc.stop()
