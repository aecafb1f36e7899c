"""The bridge's stepping state machine (sim_bridge/stepping.py) without ROS: a real Bridge over MuJoCo, a fake
clock, and a recorder in place of the node's publishers."""
import numpy as np
import pytest

from detctl_ros.sim_bridge_params import SIM_BRIDGE_PARAMS
from sim_bridge.bridge import ANSWERS_LABEL, STOP_LABEL, Bridge, Sim, episode_seed
from sim_bridge.spec import SpecError
from sim_bridge.stepping import Command, Stepper


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def wall_ns(self):
        return int(self.t * 1e9)


class Recorder:
    """The node's side (Outputs): what was published and logged; what the graph shows."""

    def __init__(self, bridge):
        self.bridge = bridge
        self.states, self.transitions, self.episodes, self.lines = [], [], [], []
        self.queued = []          # commands that arrive while a step runs (take_commands)
        self.acks, self.readers, self.publishers = 1, 0, 1

    def publish_state(self, republish):
        self.states.append((self.bridge.stamp_ns, republish))

    def publish_transition(self, tr):
        self.transitions.append(tr)

    def publish_episode(self, summary):
        self.episodes.append(summary)

    def take_commands(self):
        got, self.queued = self.queued, []
        return got

    def log(self, level, line):
        self.lines.append((level, line))

    def command_publishers(self):
        return self.publishers

    def ack_publishers(self):
        return self.acks

    def transition_readers(self):
        return self.readers

    def commander_name(self):
        return '/policy_node'

    def new_states(self):
        return [s for s, republish in self.states if not republish]


@pytest.fixture(scope='module')
def sim():
    return Sim(env_id='InvertedPendulum-v5')


def make(sim, **params):
    bridge = Bridge(sim, seed=params.get('seed', 0))
    prm = SIM_BRIDGE_PARAMS.defaults(joints=list(sim.action_map.joints), **params)
    clock = Clock()
    out = Recorder(bridge)
    return Stepper(bridge, prm, out, clock=clock, wall_ns=clock.wall_ns), out, clock


OK = Command([0.0])


def command(s, cmd):
    """What the node does with a command its gate let through: count it, hand it over."""
    s.bridge.counters['commands_received'] += 1
    s.on_command(cmd)


def test_lockstep_one_step_per_answered_stamp_and_bursts_refused(sim):
    s, out, clock = make(sim)
    s.on_command(OK)
    assert s.bridge.counters['before_first_state'] == 1 and not out.states
    s.start()
    assert out.new_states() == [0] and s.awaiting
    out.queued = [Command([1.0]), Command([0.0], STOP_LABEL)]  # sent for the state being answered
    s.on_command(OK)
    assert len(out.transitions) == 1 and out.new_states() == [0, 40_000_000]
    c = s.bridge.counters
    assert (c['burst'], c['stop_commands'], c['commands_received']) == (1, 1, 2)  # the stop is noted, not refused
    assert s.awaiting
    # written before the current state was published (DDS source timestamp): a burst, not its answer
    clock.t += 0.01
    s.on_command(Command([0.0], '', source_ns=s.state_pub_ns - 5_000_000))
    assert c['burst'] == 2 and len(out.transitions) == 1
    # a resend for an earlier stamp is refused; one naming the current stamp answers it
    s.on_command(Command([0.0], ANSWERS_LABEL + '0'))
    assert c['stale_resend'] == 1 and len(out.transitions) == 1
    s.on_command(Command([0.0], ANSWERS_LABEL + str(s.bridge.stamp_ns)))
    assert len(out.transitions) == 2
    # a bad command keeps the state waiting for a good one
    s.on_command(Command([0.0, 1.0]))
    assert c['wrong_length'] == 1 and s.awaiting and len(out.transitions) == 2
    s.on_command(OK)
    assert len(out.transitions) == 3 and [t['index'] for t in out.transitions] == [0, 1, 2]


def test_a_stale_check_is_off_with_a_negative_clock_skew_tolerance(sim):
    s, out, clock = make(sim, clock_skew_tolerance=-1.0)
    s.start()
    s.on_command(Command([0.0], '', source_ns=1))
    assert len(out.transitions) == 1


def _run_to_terminal(s, out):
    push = Command([float(s.bridge.sim.action_map.effort_hi[0])])
    for _ in range(200):
        s.on_command(push)
        if s.ending:
            return
    raise AssertionError('InvertedPendulum did not fall')


def test_the_terminal_stamp_is_answered_without_a_step_then_the_reset_state_follows(sim):
    s, out, clock = make(sim, seed=4)
    s.start()
    _run_to_terminal(s, out)
    steps, ep = len(out.transitions), out.episodes[-1]
    assert ep['terminated'] and ep['reason'] == 'env' and ep['length'] == steps and ep['uncommanded_steps'] == 0
    terminal = s.bridge.stamp_ns
    s.on_command(OK)  # the terminal state's answer: consumed, no step
    assert len(out.transitions) == steps and s.bridge.counters['terminal_answers'] == 1
    assert s.bridge.episode == 1 and out.new_states()[-1] == terminal + s.bridge.dt_ns
    assert s.bridge.current_seed == episode_seed(4, 1)


def test_without_auto_reset_an_ended_episode_waits_for_the_reset_service(sim):
    s, out, clock = make(sim, auto_reset=False)
    s.start()
    _run_to_terminal(s, out)
    s.on_command(OK)
    assert not s.awaiting and s.bridge.episode == 0
    s.on_command(OK)
    assert s.bridge.counters['episode_over'] == 1
    assert s.reset() == 'episode 1 started (seed %d)' % episode_seed(0, 1)
    assert s.awaiting and s.bridge.episode == 1


def test_reset_during_an_episode_takes_the_current_answer_first(sim):
    s, out, clock = make(sim)
    s.start()
    s.on_command(OK)
    msg = s.reset()
    assert 'starts once the current state is answered' in msg
    assert out.episodes[-1]['reason'] == 'reset_service' and out.episodes[-1]['truncated']
    assert s.bridge.counters['resets_during_episode'] == 1 and s.bridge.episode == 0
    s.on_command(OK)  # the answer to the state current at reset: discarded, then the next episode
    assert s.bridge.counters['discarded_answers'] == 1 and s.bridge.episode == 1 and len(out.transitions) == 1


def test_pause_holds_the_answer_refuses_extras_and_resume_applies_it(sim):
    s, out, clock = make(sim, start_paused=True)
    assert s.resume() == 'resumed at episode 0' and s.started  # start_paused: the first state on resume
    assert s.pause() == 'paused at episode 0 step 0'
    s.on_command(OK)
    assert s.held is not None and not out.transitions
    s.on_command(OK)
    assert s.bridge.counters['while_paused_extra'] == 1
    s.on_republish_tick()  # paused: nothing republished, no timeout
    assert len(out.states) == 1
    s.resume()
    assert len(out.transitions) == 1 and s.held is None and s.awaiting


def test_a_consumer_behind_by_the_window_holds_the_answer_until_it_caught_up_or_left(sim):
    s, out, clock = make(sim, transitions_window=2, transitions_depth=8, ack_timeout=5.0)
    s.start()
    s.on_ack('trainer', '0')
    s.on_command(OK)
    s.on_command(OK)
    assert len(out.transitions) == 2
    s.on_command(OK)  # 2 behind: held
    assert s.held is not None and s.bridge.counters['ack_holds'] == 1 and len(out.transitions) == 2
    clock.t += 0.5
    s.on_ack('trainer', '1')  # 2 published, it expects 1 next: 1 behind, the held answer goes
    assert len(out.transitions) == 3 and s.ack_hold_s == pytest.approx(0.5)
    s.on_command(OK)  # index 3 - 1 = 2: held again
    assert s.held is not None
    s.on_ack('trainer', 'x')
    assert s.bridge.counters['bad_acks'] == 1 and s.held is not None
    out.acks = 0  # the consumer left the graph: no waiting for its timeout
    s.on_republish_tick()
    assert s.held is None and len(out.transitions) == 4 and s.bridge.counters['ack_expired'] == 1
    with pytest.raises(SpecError, match='must be below transitions_depth'):
        make(sim, transitions_window=8, transitions_depth=8)


def test_wait_for_consumers_starts_once_they_acknowledge_and_are_matched(sim):
    s, out, clock = make(sim, wait_for_consumers=1)
    assert not s.on_wait_tick()
    s.on_ack('trainer', '-1')
    assert not s.on_wait_tick()  # acknowledging, but our writer has not matched its reader yet
    out.readers = 1
    assert s.on_wait_tick() and s.started and out.new_states() == [0]
    assert s.resume() == 'was not paused at episode 0'


def test_lockstep_timeouts_after_the_start_up_grace_then_truncation(sim):
    s, out, clock = make(sim, lockstep_timeout=1.0, republish_period=0.1)
    s.start()
    for _ in range(30):  # 3 s without any command: start-up, announced once, not a timeout
        clock.t += 0.1
        s.on_republish_tick()
    c = s.bridge.counters
    assert c['lockstep_timeouts'] == 0 and c['republished'] == 30
    assert sum('waiting for the first command' in line for _, line in out.lines) == 1
    command(s, OK)
    for _ in range(12):
        clock.t += 0.1
        s.on_republish_tick()
    assert c['lockstep_timeouts'] == 1 and s.bridge.episode == 0  # 'wait': still the same episode
    assert any('still waiting' in line for _, line in out.lines)
    s.params = SIM_BRIDGE_PARAMS.updated(s.params, {'on_lockstep_timeout': 'truncate'})  # a live change
    for _ in range(11):
        clock.t += 0.1
        s.on_republish_tick()
    assert c['lockstep_timeouts'] == 2 and out.episodes[-1]['reason'] == 'lockstep_timeout'
    assert out.episodes[-1]['length'] == 1 and s.bridge.episode == 1 and s.awaiting


def test_realtime_waits_for_the_commander_then_steps_on_the_schedule(sim):
    s, out, clock = make(sim, mode='realtime', republish_period=0.1, command_timeout=0.5)
    period = s.period
    s.start()
    for _ in range(5):
        clock.t += period
        s.on_realtime_tick()
    assert not out.transitions and s.rt_waiting and sum(r for _, r in out.states) >= 1  # held, republished
    s.on_command(Command([0.5], '', source_ns=s.state_pub_ns - 1))  # written before the first state
    assert s.bridge.counters['before_first_state'] == 1 and s.rt_waiting
    s.on_command(Command([0.5]))
    assert not s.rt_waiting and any('/policy_node answered the first state' in line for _, line in out.lines)
    s.on_command(Command([0.6]))  # replaced before a step used it
    assert s.bridge.counters['commands_superseded'] == 1
    s.on_realtime_tick()
    assert len(out.transitions) == 1
    np.testing.assert_array_equal(out.transitions[0]['action'], s.bridge.check_command([0.6])[0])
    clock.t += period
    s.on_realtime_tick()
    clock.t += 0.1 * period  # woke early: not due
    s.on_realtime_tick()
    assert len(out.transitions) == 2
    clock.t += 3.05 * period  # late: the due steps are caught up back to back
    s.on_realtime_tick()
    assert len(out.transitions) == 5 and s.bridge.counters['period_overruns'] == 1
    clock.t += 50 * period  # a stall: MAX_CATCHUP steps, the rest of the backlog dropped
    s.on_realtime_tick()
    assert len(out.transitions) == 5 + Stepper.MAX_CATCHUP
    assert s.bridge.counters['steps_dropped'] == 39  # 49.15 periods late, 10 run: 39 whole periods dropped
    # past command_timeout since the held command: zero effort, counted as uncommanded (per episode)
    zero = [t['action'] for t in out.transitions[-Stepper.MAX_CATCHUP:]]
    assert all((a == s.bridge.zero_ctrl).all() for a in zero)
    assert s.bridge.counters['command_timeouts'] == Stepper.MAX_CATCHUP
    assert s.uncommanded + sum(e['uncommanded_steps'] for e in out.episodes) == Stepper.MAX_CATCHUP
    timing = s.timing()
    assert timing['waiting_for_commander'] == 0 and timing['tick_late_max_ms'] > 0


def test_realtime_without_wait_for_commander_steps_at_once_with_zero_effort(sim):
    s, out, clock = make(sim, mode='realtime', wait_for_commander=False)
    s.start()
    s.on_realtime_tick()
    assert len(out.transitions) == 1 and s.uncommanded == 1
    assert (out.transitions[0]['action'] == s.bridge.zero_ctrl).all()
    clock.t += s.period
    s.on_realtime_tick()
    assert s.timing()['realtime_factor'] != s.timing()['realtime_factor']  # nan: fewer than 3 steps timed
