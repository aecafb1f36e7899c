"""The safety supervisor in a real policy_node process over real topics; the test's rclpy probe plays the robot.

Soft start after activate, a latched e-stop over `~/estop` (damping, then zero, then silence until cleared
and re-activated, activation refused while it is engaged), the e-stop service, and the joint guard.
"""
import signal

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from policy_node_harness import QOS, SEC, Probe, Proc
from test_policy_node_topics import ckpt, reference  # noqa: F401 - the briefly trained Hopper and its reference

pytestmark = pytest.mark.timeout(240)
NAMES = ['rootx', 'rootz', 'rooty', 'thigh_joint', 'leg_joint', 'foot_joint']  # the reference's order
KD = 1.5


@pytest.fixture(scope='module')
def robot(reference):  # noqa: F811 -- the imported fixture, requested by name
    """The Hopper of test_policy_node_topics' reference with joints moving, and the efforts the actor gives it."""
    from sim_bridge.spec import ActionMap
    actor, pos, vel = reference['actor'], reference['pos'], reference['vel'].copy()
    vel[3:] = [2.0, -3.0, 1.0]  # joint velocities the damping acts on
    amap = ActionMap(actor.manifest['action_spec'])
    obs = np.concatenate([pos[1:], np.clip(vel, -10, 10)])  # Hopper-v5's observation
    return pos, vel, np.clip(amap.ctrl_to_effort(actor.act(obs)), amap.effort_lo, amap.effort_hi)


def test_soft_start_estop_damping_then_zero_and_stays_stopped_until_cleared_and_reactivated(ckpt, robot,  # noqa: F811
                                                                                           tmp_path):
    pos, vel, effort = robot
    proc = Proc('policy_node', {'checkpoint': ckpt, 'ramp_s': 1.0, 'stop_behaviour': 'damping',
                                'damping_kd': [KD], 'damping_s': 2.0, 'watchdog_timeout': 0.0,
                                'diagnostics_period': 0.2}, str(tmp_path))
    probe = Probe()
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        estop = probe.node.create_publisher(Bool, '/policy_node/estop', QOS)
        set_estop = probe.node.create_client(SetBool, '/policy_node/set_estop')
        assert probe.spin_until(lambda: estop.get_subscription_count() > 0, 10)
        t = [100 * SEC]

        def state(wait=True, timeout=3.0):
            t[0] += SEC // 4
            return probe.send_state(t[0], NAMES, pos, vel, wait=wait, timeout=timeout)

        # soft start (no env_spec: a robot): effort x 0, 0.25, 0.5, 0.75, then the actor's own
        ramp = [state() for _ in range(6)]
        for k, got in enumerate(ramp):
            want = effort * min(1.0, k * 0.25)
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12), (k, got, want)
        assert ramp[5].tobytes() == effort.tobytes()

        # e-stop over the topic: the states that follow get -kd*qdot for damping_s of state time, then zero
        estop.publish(Bool(data=True))
        assert probe.spin_until(lambda: probe.state() == 'inactive', 5), proc.text()
        damping = -KD * vel[3:]
        got = [state(timeout=0.6) for _ in range(10)]
        n_damp = next(i for i, g in enumerate(got) if g is None or not g.any())
        assert all(np.array_equal(g, damping) for g in got[:n_damp]), got
        # 2 s of state time at 0.25 s a state (8 states), unless the wall clock (also 2 s) ended it first
        assert 3 <= n_damp <= 8, got
        assert got[n_damp] is not None and not got[n_damp].any(), ('then one zero', got)
        assert probe.command_labels[-1] == ['stop'] and all(g is None for g in got[n_damp + 1:]), got
        assert state(timeout=0.6) is None  # stopped: nothing more, the controller holds zero
        estop.publish(Bool(data=True))  # latched: a repeat changes nothing
        probe.spin_for(0.2)

        # activation is refused while the e-stop is engaged
        assert not probe.transition(Transition.TRANSITION_ACTIVATE)
        assert probe.state() == 'inactive' and state(timeout=0.6) is None
        assert 'activate refused: the e-stop is engaged' in proc.text()

        # cleared: still stopped until activated; then soft start again
        estop.publish(Bool(data=False))
        probe.spin_for(0.3)
        assert probe.state() == 'inactive' and state(timeout=0.6) is None
        assert probe.transition(Transition.TRANSITION_ACTIVATE)
        again = [state() for _ in range(5)]
        assert not again[0].any() and np.allclose(again[2], effort * 0.5, rtol=1e-12, atol=1e-12)
        assert again[4].tobytes() == effort.tobytes()

        # the service engages and clears it too
        res = probe.call(set_estop, SetBool.Request(data=True))
        assert res.success and 'engaged' in res.message
        assert probe.spin_until(lambda: probe.state() == 'inactive', 5)
        assert probe.spin_until(lambda: probe.diag.get('estop') == '1' and probe.diag.get('stops_estop') == '2', 5), \
            probe.diag
        assert probe.diag['_message'] == 'e-stop engaged' and probe.diag['ramps'] == '2'
        assert probe.call(set_estop, SetBool.Request(data=False)).success
        log = proc.text()
        assert log.count('E-STOP engaged') == 2 and log.count('soft start: effort ramps') == 2
    finally:
        probe.close()
        proc.stop(signal.SIGKILL)


def test_joint_guard_stops_and_deactivates(ckpt, robot, tmp_path):  # noqa: F811
    pos, vel, effort = robot
    proc = Proc('policy_node', {'checkpoint': ckpt, 'soft_start': 'never', 'guard_margin': 0.1, 'guard_from_env': True,
                                'watchdog_timeout': 0.0, 'diagnostics_period': 0.2}, str(tmp_path))
    probe = Probe()
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        assert probe.send_state(1 * SEC, NAMES, pos, vel).tobytes() == effort.tobytes()
        bent = pos.copy()
        bent[5] = 0.785398 + 0.05  # foot_joint past its range, within the margin: served
        assert probe.send_state(2 * SEC, NAMES, bent, vel).any()
        bent[5] = 0.785398 + 0.2  # beyond range + margin: stop (zero), inactive
        got = probe.send_state(3 * SEC, NAMES, bent, vel)
        assert got is not None and not got.any()
        assert probe.spin_until(lambda: probe.state() == 'inactive', 5)
        assert probe.send_state(4 * SEC, NAMES, pos, vel, timeout=0.6) is None
        log = proc.text()
        assert 'joint guard: foot_joint' in log and log.count('joint guard') == 1
        assert probe.spin_until(lambda: probe.diag.get('guard_trips') == '1' and probe.diag.get('stops_guard') == '1',
                                5), probe.diag
        assert probe.transition(Transition.TRANSITION_ACTIVATE)  # not latched beyond the lifecycle
        assert probe.send_state(5 * SEC, NAMES, pos, vel).tobytes() == effort.tobytes()
    finally:
        probe.close()
        proc.stop(signal.SIGKILL)
