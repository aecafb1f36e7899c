"""The safety supervisor's rules (detctl_ros/safety.py), each on its own, without ROS; control-rate matching
(policy_logic.RateMatch); the one-commander gate (sim_bridge/commander.py)."""
import math

import numpy as np
import pytest

from detctl_ros import safety
from detctl_ros.policy_logic import RateMatch
from sim_bridge.commander import CommanderGate, names_node

JOINTS = ['hip', 'knee']
LO, HI = np.array([-10.0, -5.0]), np.array([10.0, 5.0])
NAMES = ['slider', 'hip', 'knee']  # joint_states order (an extra joint, another order)


def sup(**kw):
    s = safety.Supervisor(JOINTS, LO, HI, **kw)
    s.activate(ramp=kw.get('ramp_s', 0) > 0)
    return s


def test_nominal_effort_passes_through_as_the_same_array():
    s = sup()
    e = np.array([3.0, -2.0])
    assert s.command(e, 1.0, NAMES, [0, 0, 0]) is e  # bit-exact lockstep: not even a copy
    assert all(v == 0 for v in s.counts.values()) and not s.events


def test_effort_limits_default_spec_and_tighter_by_parameter():
    spec = {'joints': ['knee', 'hip'], 'effort_range': [[-5, 5], [-10, 10]]}
    lo, hi = safety.effort_bounds(spec, JOINTS)
    assert lo.tolist() == [-10, -5] and hi.tolist() == [10, 5]
    lo, hi = safety.effort_bounds(spec, JOINTS, safety.per_joint([4.0], 2, 'effort_limits'))
    assert lo.tolist() == [-4, -4] and hi.tolist() == [4, 4]
    s = safety.Supervisor(JOINTS, lo, hi)
    s.activate(False)
    assert s.command(np.array([9.0, -1.0]), 0.0).tolist() == [4.0, -1.0]
    assert s.command(np.array([9.0, -9.0]), 0.01).tolist() == [4.0, -4.0]
    assert s.counts['effort_limited'] == 2 and len([k for k, _ in s.events if k == 'effort_limited']) == 1
    with pytest.raises(ValueError):
        safety.per_joint([1.0, 2.0, 3.0], 2, 'effort_limits')
    with pytest.raises(ValueError):
        safety.per_joint([-1.0], 2, 'effort_limits')


def test_slew_rate_limits_the_change_per_second_of_state_time():
    s = sup(slew_rate=np.array([100.0, 100.0]))
    assert s.command(np.array([8.0, 0.0]), 1.0).tolist() == [0.0, 0.0]  # from rest: no time has passed
    out = s.command(np.array([8.0, -4.0]), 1.01)  # 10 ms: at most 1 per joint
    assert np.allclose(out, [1.0, -1.0])
    out = s.command(np.array([8.0, -4.0]), 1.03)
    assert np.allclose(out, [3.0, -3.0])
    assert s.counts['slew_limited'] == 3


def test_soft_start_ramps_over_ramp_s_of_state_time_then_passes_through():
    s = sup(ramp_s=0.5)
    e = np.array([8.0, 4.0])
    got = [s.command(e, 10.0 + k * 0.125).copy() for k in range(6)]
    assert [g[0] for g in got] == [0.0, 2.0, 4.0, 6.0, 8.0, 8.0]
    assert s.command(e, 11.0) is e and s.counts['ramps'] == 1
    s.cancel_ramp()
    s.activate(ramp=False)
    assert s.command(e, 20.0) is e  # lockstep: no ramp


def test_zero_stop_and_damping_stop_then_zero():
    s = sup()
    assert s.begin_stop('deactivate', 0.0).tolist() == [0.0, 0.0] and s.state == 'stopped'
    assert s.begin_stop('deactivate', 0.0) is None  # stopped already: nothing more
    s = sup(stop='damping', kd=np.array([2.0, 100.0]), damping_s=0.1)
    s.command(np.array([1.0, 1.0]), 5.0)
    assert s.begin_stop('estop', 100.0) is None and s.stopping
    d = s.stop_command(5.01, 100.0, NAMES, [9.0, 1.0, -1.0])  # hip 1 rad/s, knee -1
    assert d.tolist() == [-2.0, 5.0]  # -kd*qdot, clamped to the knee's 5
    d = s.stop_command(5.05, 100.01, NAMES, [0.0, np.nan, 0.5])
    assert d.tolist() == [0.0, -5.0]  # a NaN velocity gets no damping
    assert s.stop_command(5.11, 100.02, NAMES, [0.0, 1.0, 1.0]).tolist() == [0.0, 0.0]  # damping_s of state time
    assert s.state == 'stopped' and s.counts['stops_estop'] == 1
    s.activate(False)
    s.begin_stop('guard', 200.0)
    assert s.expire(200.05) is None and s.expire(200.2).tolist() == [0.0, 0.0]  # no states: wall clock ends it
    assert s.state == 'stopped'


def test_shutdown_and_watchdog_stop_with_zero_even_with_damping():
    s = sup(stop='damping', damping_s=1.0)
    assert s.begin_stop('shutdown', 0.0).tolist() == [0.0, 0.0]
    s = sup(stop='damping', damping_s=1.0, ramp_s=0.2)
    e = np.array([8.0, 4.0])
    s.command(e, 0.0)
    s.command(e, 1.0)
    s.watchdog(ramp=True)  # the node sends zero; the next state ramps again
    assert s.counts['stops_watchdog'] == 1 and s.state == 'running'
    assert s.command(e, 3.0).tolist() == [0.0, 0.0] and s.command(e, 3.1)[0] == pytest.approx(4.0)


def test_bad_input_damps_while_it_lasts_with_damping_and_keeps_the_fallback_otherwise():
    zero = np.zeros(2)
    s = sup()
    assert s.bad_input(1.0, NAMES, [0, 1, 1], zero) is zero
    s = sup(stop='damping', kd=np.array([1.0, 1.0]), damping_s=0.05)
    assert s.bad_input(1.0, NAMES, [0, 2, 3], zero).tolist() == [-2.0, -3.0]
    assert s.bad_input(1.04, NAMES, [0, 2, 3], zero).tolist() == [-2.0, -3.0]
    assert s.bad_input(1.06, NAMES, [0, 2, 3], zero) is zero  # damping_s of bad states: zero
    hold = np.array([1.0, 1.0])
    assert s.bad_input(1.07, NAMES, [0, 2, 3], hold) is hold  # on_bad_input hold is left alone
    s.command(np.array([1.0, 1.0]), 2.0)  # a good state ends the run
    assert s.bad_input(2.01, NAMES, [0, 2, 3], zero).tolist() == [-2.0, -3.0]


def test_joint_guard_trips_beyond_range_plus_margin_only():
    g = safety.JointGuard({'hip': [-1.0, 1.0], 'knee': [0.0, 2.0], 'absent': [0, 1]}, 0.1)
    assert g.check(NAMES, [5.0, 1.05, 0.0]) is None  # inside the margin; slider unguarded
    assert g.check(NAMES, [5.0, 0.0, -0.2]) == ('knee', -0.2, 0.0, 2.0)
    assert g.check(['knee', 'hip'], [1.0, -1.2])[0] == 'hip'  # another layout
    assert g.check(NAMES, [0.0, math.nan, 0.0]) is None  # NaN is the input checks' to report
    s = safety.Supervisor(JOINTS, LO, HI, guard=g)
    s.activate(False)
    assert s.command(np.array([1.0, 1.0]), 0.0, NAMES, [5.0, 0.0, 2.5]) is None
    assert s.counts['guard_trips'] == 1 and s.events[-1][0] == 'guard'


def test_joint_limits_come_from_the_trained_env():
    dt, limits = safety.env_facts('Hopper-v5')
    assert dt == pytest.approx(0.008)
    assert limits['foot_joint'] == pytest.approx([-0.785398, 0.785398], abs=1e-5)
    assert 'rootx' not in limits  # unlimited joints are not guarded


def test_rate_match_decimates_a_faster_stream_to_the_trained_period():
    r = RateMatch(0.008)
    ms = 1_000_000
    answered = [t for t in range(0, 200 * ms, 2 * ms) if r.admit(t)]  # a 500 Hz broadcaster
    gaps = np.diff(answered)
    assert abs(np.mean(gaps) - 8 * ms) < 0.2 * ms and gaps.min() >= 6 * ms
    assert r.decimated == 100 - len(answered) and not r.slow()
    same = RateMatch(0.008)
    assert all(same.admit(t) for t in range(0, 100 * 8 * ms, 8 * ms))  # the trained rate: every state
    slow = RateMatch(0.008)
    assert all(slow.admit(t) for t in range(0, 50 * 20 * ms, 20 * ms)) and slow.slow()
    assert 1 / slow.input_period_s == pytest.approx(50.0)
    assert r.admit(0)  # a restarted source (stamps from 0 again) is answered at once


def test_commander_gate_first_matched_named_and_refusals():
    g = CommanderGate()
    g.update([(b'p', '/policy_node')])
    assert g.admit(b'p') == 'commander'
    g.update([(b'p', '/policy_node'), (b'r', '/rogue')])
    assert g.admit(b'r') == 'other' and g.admit(b'r') == 'other' and g.refused_total == 2
    assert sum(line.startswith('refusing') for line in g.events) == 1  # logged once per publisher
    assert g.admit(b'p') == 'commander'
    g.update([(b'r', '/rogue')])  # the commander left: the next one matched takes over
    assert g.commander == b'r' and any('left' in e for e in g.events)

    named = CommanderGate('policy_node')
    named.update([(b'r', '/rogue'), (b'p', '/env0/policy_node')])
    assert named.commander == b'p' and named.admit(b'r') == 'other'
    assert names_node('/env0/policy_node', '/env0/policy_node') and not names_node('/x/policy_node', '/policy_node')

    tie = CommanderGate()
    tie.update([(b'a', '/a'), (b'b', '/b')])  # two at once: whichever commands first
    assert tie.commander is None and tie.admit(b'b') == 'commander' and tie.admit(b'a') == 'other'

    late = CommanderGate()
    late.update([(b'p', '/policy_node')])
    assert late.admit(b'r') == 'unknown' and not late.admit_unknown(b'r')  # refused before discovery named it
    assert not any(line.startswith('refusing') for line in late.events)
    late.update([(b'p', '/policy_node'), (b'r', '/rogue')])
    assert [line for line in late.events if line.startswith('refusing')] == [
        'refusing effort commands from /rogue: the commander is /policy_node']  # named once the graph shows it
    late.update([(b'p', '/policy_node'), (b'r', '/rogue')])
    assert sum(line.startswith('refusing') for line in late.events) == 1
    ghost = CommanderGate()
    ghost.update([(b'p', '/policy_node')])
    ghost.admit_unknown(b'g')
    for _ in range(CommanderGate.PROVISIONAL_LOOKS):
        ghost.update([(b'p', '/policy_node')])
    assert sum(line.startswith('refusing effort commands from ?') for line in ghost.events) == 1

    early = CommanderGate()
    assert early.admit(b'x') == 'unknown' and early.admit_unknown(b'x')  # before discovery showed it
    early.update([])
    assert early.commander == b'x'  # kept while discovery catches up
    assert early.admit(None) == 'commander'  # no GIDs: everything is admitted
    assert early.ambiguous(identifies=False) is False
