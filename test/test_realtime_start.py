"""Realtime start of the sim_bridge executable (real subprocess, real DDS on loopback).

A realtime bridge holds its first state (republished, no step, zero effort) until a commander answers it,
so a policy that takes seconds to load drives each episode from its first step; commands that come faster
than the control period are counted as superseded (the newest is held), not refused as lockstep bursts.
"""
import numpy as np
import pytest

from test_sim_bridge import ros, start  # noqa: F401 - the bridge fixtures

pytestmark = pytest.mark.timeout(180)


def test_realtime_holds_the_first_state_until_a_commander_answers_it(start):  # noqa: F811
    proc, probe = start('/rts', env='InvertedPendulum-v5', mode='realtime', seed=3, diagnostics_period=0.3,
                        republish_period=0.1)
    probe.spin_for(1.5)  # no commander: nothing may step
    stamps = {s for s, _, _ in probe.states}
    assert len(stamps) == 1 and len(probe.states) >= 5, ('the first state, republished', len(probe.states))
    assert not probe.transitions and probe.counter('steps') == 0 and probe.counter('waiting_for_commander') == 1
    first = probe.states[0][1]
    probe.send([2.0])  # gear 100: ctrl 0.02
    probe.spin_until(lambda: len(probe.transitions) >= 3, 5, 'steps once answered')
    tr = probe.transitions[0]
    assert tr['step'] == 0 and tr['episode'] == 0 and tr['action'][0] == 2.0 / 100.0
    assert np.array_equal(tr['obs'][:1], np.array(first.position[:1])), 'the held state is the one stepped from'
    assert probe.counter('waiting_for_commander') == 0
    assert 'answered the first state' in proc.output()


def test_without_wait_for_commander_it_steps_at_once_and_says_the_episode_was_not_commanded(start):  # noqa: F811
    proc, probe = start('/rtn', env='InvertedPendulum-v5', mode='realtime', seed=0, wait_for_commander=False,
                        max_episode_steps=20)
    probe.spin_until(lambda: probe.episodes, 10, 'an episode under zero effort')
    ep = probe.episodes[0]
    assert ep['length'] == 20 and ep['uncommanded_steps'] == 20, ep


def test_commands_faster_than_the_period_are_superseded_not_bursts(start):  # noqa: F811
    proc, probe = start('/rtb', env='InvertedPendulum-v5', mode='realtime', seed=1, diagnostics_period=0.3)
    probe.send([1.0])
    probe.spin_until(lambda: probe.transitions, 5, 'stepping')
    for k in range(20):  # 20 commands in ~0.1 s: 2-3 control periods of 40 ms
        probe.send([1.0 + k * 0.01])
        probe.spin_for(0.005)
    probe.spin_for(0.15)  # within command_timeout (0.5 s): the newest one is what the steps hold
    assert abs(probe.transitions[-1]['action'][0] - 1.19 / 100.0) < 1e-12
    assert probe.counter('commands_superseded') >= 10
    assert probe.counter('burst', fresh=False) == 0
    assert 'lockstep state' not in proc.output()
