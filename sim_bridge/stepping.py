"""The sim_bridge's stepping state machine, lockstep and realtime: when a state is published, republished,
answered, held, stepped, timed out or refused, and why. No ROS here.

Lockstep: every published state stamp waits for exactly one command. The answer to a normal state is applied
for one step; the answer to a terminal state (or to the state current when reset was called) is consumed
without stepping, then the next episode's reset state is published. While waiting, the current state is
republished with the same stamp so late joiners get going. A command that cannot be the current state's
answer is refused: written before the state was published (a burst, by its DDS source timestamp), a resend
naming another stamp, a second one for a state, one after the episode ended. Flow control (flow.AckWindow):
while a consumer of the transitions is `transitions_window` or more behind, the answer is held (as when
paused) and applied once it caught up, so a slow trainer loses nothing.

Realtime: one step per control period on the wall-clock schedule, with the newest command held (zero-order
hold, zero effort after `command_timeout`); late ticks are caught up (up to MAX_CATCHUP steps), a longer stall
drops the backlog; with wait_for_commander the first state waits (republished, no step) for its answer.

The rclpy node (detctl_ros/sim_bridge_node.py) converts messages and wires entities: it hands this machine
each command the commander gate let through (as a `Command`), calls its timers and services, and does what it
asks through `Outputs`. Times come from `clock` (monotonic s) and `wall_ns` (the clock DDS stamps with).
"""
from __future__ import annotations

import collections
import time
from typing import NamedTuple, Protocol

import numpy as np

from sim_bridge.bridge import STOP_LABEL, Throttle, answered_stamp, episode_seed
from sim_bridge.flow import AckWindow
from sim_bridge.spec import SpecError


class Command(NamedTuple):
    """An effort command as the machine sees it: the efforts, the label of its first layout dimension ('' for
    none: STOP_LABEL or an answers_stamp_ns label), the DDS source timestamp (ns; 0 = unknown)."""
    data: object
    label: str = ''
    source_ns: int = 0


class Outputs(Protocol):
    """What the node does for the machine."""

    def publish_state(self, republish: bool) -> None:
        """Publish the bridge's current state (joint_states, odom, observation_extras; a new one also /clock)."""

    def publish_transition(self, tr: dict) -> None: ...

    def publish_episode(self, summary: dict) -> None: ...

    def take_commands(self) -> list:
        """The Commands queued and not taken yet (lockstep: sent before the new state existed, a burst)."""

    def log(self, level: str, line: str) -> None:
        """level: 'info' or 'warn'."""

    def command_publishers(self) -> int: ...

    def ack_publishers(self) -> int:
        """Publishers matched on transitions_ack (none: every acknowledging consumer left)."""

    def transition_readers(self) -> int:
        """Readers matched on the transitions publisher."""

    def commander_name(self) -> str:
        """The commander the gate chose ('' before it chose one)."""


class Stepper:
    """The stepping state of one bridge. `params`: the node's typed parameters (detctl_ros.sim_bridge_params);
    the node replaces it after an accepted change (the timeouts are live)."""

    FIRST_COMMAND_GRACE_S = 10.0  # lockstep: the first state's wait is start-up, not a timeout, this long
    MAX_CATCHUP = 10  # realtime: steps run back to back when ticks come late, before the backlog is dropped

    def __init__(self, bridge, params, out: Outputs, command_topic='effort_controller/commands',
                 clock=time.monotonic, wall_ns=time.time_ns):
        self.bridge, self.params, self.out = bridge, params, out
        self.command_topic = command_topic
        self.clock, self.wall_ns = clock, wall_ns
        self.mode = params.mode
        self.lockstep = self.mode == 'lockstep'
        self.period = params.control_period or bridge.sim.dt
        window, depth = params.transitions_window, params.transitions_depth
        if window >= depth:
            raise SpecError(f'transitions_window ({window}) must be below transitions_depth ({depth}): a '
                            'consumer that far behind could lose samples DDS can no longer repair')
        try:
            self.flow = AckWindow(window, params.ack_timeout)
        except ValueError as e:
            raise SpecError(str(e)) from e
        tol = params.clock_skew_tolerance
        self.stale_tolerance_ns = int(tol * 1e9) if tol >= 0 else -1
        self.throttle = Throttle(1.0)
        bridge.counters.update(terminal_answers=0, discarded_answers=0, ack_holds=0, ack_expired=0, bad_acks=0,
                               other_commander=0, commands_superseded=0)
        self.state_pub_ns = 0      # wall time (ns) the current stamp was first published: older commands are stale
        self.announced_wait = False  # the start-up "waiting for the first command" line was logged
        self.started_wall = 0.0    # monotonic time of the first state
        self.ack_hold_s = 0.0      # lockstep: wall time spent holding for slow consumers
        self.hold_since = None     # when the current hold began (None = not holding for a consumer)
        self.started = False       # first state published
        self.paused = bool(params.start_paused)
        self.awaiting = False      # lockstep: the current stamp has not been answered yet
        self.ending = None         # lockstep: the next answer ends the episode (reason) instead of stepping
        self.pending_reset = False  # a reset was asked for (service / lockstep timeout) and is not done yet
        self.held = None           # lockstep: answer kept while paused; realtime: latest command (ZOH)
        self.held_wall = -1e18
        self.published_wall = 0.0  # wall time of the current stamp's first publish (or last timeout)
        self.last_publish_wall = 0.0
        self.held_fresh = False    # realtime: the held command has not been applied by a step yet
        self.wait_for_commander = self.mode == 'realtime' and bool(params.wait_for_commander)
        self.rt_waiting = False    # realtime: the first state waits for the commander's answer
        self.uncommanded = 0       # steps of this episode applied with zero effort for lack of a command
        self.rt_next = None        # realtime: wall-clock time the next step is due
        # realtime: monotonic time of each step over the last 2 s, for the real-time factor
        self.rt_steps = collections.deque(maxlen=max(3, int(round(2.0 / self.period)) + 1))
        self.rt_total = None       # realtime: (wall, steps) at the start of stepping, for the overall factor
        self.rtf = self.rtf_total = float('nan')
        self.late_s = []           # realtime: lateness of each tick (s), for the period report
        self.wait_for_consumers = int(params.wait_for_consumers)
        self.wait_since = self.clock()

    # ------------------------------------------------------------------------------------ start
    def consumers_ready(self) -> bool:
        # both directions of discovery: our writer matched their readers, and they acknowledge (a consumer
        # acknowledges once its reader matched our writer: transition_msg.Acknowledger)
        n = self.wait_for_consumers
        return self.flow.live(self.clock()) >= n and self.out.transition_readers() >= n

    def on_wait_tick(self) -> bool:
        """wait_for_consumers: start once they are there. True when the wait is over (its timer may stop)."""
        if self.started:  # the reset service started us meanwhile
            return True
        if self.paused or not self.consumers_ready():
            return False
        self.out.log('info', f'{len(self.flow.consumers)} transitions consumer(s) after '
                             f'{self.clock() - self.wait_since:.2f} s: starting')
        self.start()
        return True

    # ------------------------------------------------------------------------------------ episodes
    def publish_state(self, republish=False):
        if not republish:
            self.state_pub_ns = self.wall_ns()  # before the first byte goes out: answers are written later
        self.out.publish_state(republish)
        now = self.clock()
        self.last_publish_wall = now
        if republish:
            self.bridge.counters['republished'] += 1
            return
        self.published_wall = now

    def publish_episode(self, reason, terminated=False, truncated=False):
        summary = self.bridge.episode_summary(reason, terminated, truncated)
        # realtime: steps given zero effort because no command was there (0 = the commander drove all of it)
        summary['uncommanded_steps'] = self.uncommanded
        self.uncommanded = 0
        self.out.publish_episode(summary)
        self.out.log('info', f"episode {summary['episode']} ended ({reason}): return {summary['return']:.3f}, "
                             f"length {summary['length']}")

    def start(self):
        self.bridge.start_episode()
        self.started, self.started_wall = True, self.clock()
        self.rt_waiting = self.wait_for_commander
        if self.rt_waiting:
            self.out.log('info', f'realtime: holding the first state until a commander answers it on '
                                 f'{self.command_topic} (wait_for_commander; republished every '
                                 f'{self.params.republish_period:g}s, no step until then)')
        self.publish_state()
        self.awaiting = True

    def next_episode(self):
        self.ending = None
        self.held = None
        if self.bridge.done and not self.params.auto_reset and not self.pending_reset:
            self.awaiting = False  # terminal state answered; wait for the reset service
            return
        self.pending_reset = False
        self.bridge.start_episode()
        self.publish_state()
        self.awaiting = True

    def apply(self, ctrl):
        """Lockstep: the answer to the current stamp. Steps once, or ends the episode if that is due."""
        self.awaiting = False
        if self.ending is not None:
            self.bridge.counters['terminal_answers' if self.ending == 'env' else 'discarded_answers'] += 1
            self.next_episode()
            return
        self.step_and_publish(ctrl)

    def step_and_publish(self, ctrl):
        tr = self.bridge.step(ctrl)
        if self.lockstep:
            # anything that arrived while stepping was sent before the new state existed: a burst
            for cmd in self.out.take_commands():
                self.bridge.counters['commands_received'] += 1
                self.reject('burst', cmd)
        self.publish_state()
        self.out.publish_transition(tr)
        if tr['terminated'] or tr['truncated']:
            self.publish_episode('env', tr['terminated'], tr['truncated'])
            if self.lockstep:
                self.ending = 'env'  # the terminal stamp is answered too; then the reset state follows
                self.awaiting = True
            elif self.params.auto_reset:
                self.bridge.start_episode()
                self.publish_state()
        elif self.lockstep:
            self.awaiting = True

    # ------------------------------------------------------------------------------------ commands
    def reject(self, reason, cmd: Command):
        if reason in ('burst', 'episode_over') and cmd.label == STOP_LABEL:
            # a policy's labelled stop after its last answer: the lockstep sim holds either way; noted, not refused
            self.bridge.counters['stop_commands'] += 1
            self.out.log('info', f'a policy stopped (its zero-effort stop command came after its last answer): '
                                 f'holding at episode {self.bridge.episode} step {self.bridge.step_in_episode}')
            return
        self.bridge.counters[reason] += 1
        if self.throttle.ready(reason):
            more = self.throttle.take_suppressed(reason)
            self.out.log('warn', f'refused: {self.bridge.describe_reject(reason, cmd.data)} '
                                 f'[{self.bridge.counters[reason]} so far{f", {more} not logged" if more else ""}]')

    def stale(self, cmd: Command) -> bool:
        """Lockstep: was this command written before the current state was published? Then it cannot be an
        answer to it (a burst, or a late answer to an earlier state). DDS source timestamps and our publish
        time are the same system clock on one host; across hosts allow `clock_skew_tolerance`."""
        if self.stale_tolerance_ns < 0:
            return False
        return 0 < cmd.source_ns < self.state_pub_ns - self.stale_tolerance_ns

    def on_command(self, cmd: Command):
        """A command from the commander (the node counted it in commands_received and gated it)."""
        if not self.started:
            self.reject('before_first_state', cmd)
            return
        if not self.lockstep:
            ctrl, reason = self.bridge.check_command(cmd.data)
            if reason:
                self.reject(reason, cmd)
                return
            now = self.clock()
            if self.rt_waiting:
                if self.stale(cmd):
                    self.reject('before_first_state', cmd)  # written before the first state: no answer to it
                    return
                self.rt_waiting = False
                self.out.log('info', f'realtime: {self.out.commander_name() or "a commander"} answered the first '
                                     f'state after {now - self.started_wall:.2f}s: stepping')
            if self.held_fresh:
                # replaced before a step used it: the zero-order hold applies the newest (a commander faster
                # than the control period, or catch-up steps); counted, not refused
                self.bridge.counters['commands_superseded'] += 1
            self.held, self.held_wall, self.held_fresh = ctrl, now, True
            return
        if self.stale(cmd):
            self.reject('burst', cmd)  # written before the current state existed: not its answer
            return
        if answered_stamp(cmd.label) not in (None, self.bridge.stamp_ns):
            self.reject('stale_resend', cmd)  # a policy's resend for a state we already stepped past
            return
        if not self.awaiting:
            if self.paused and self.held is not None:
                self.reject('while_paused_extra', cmd)
            else:
                self.reject('episode_over' if self.bridge.done and self.ending is None else 'burst', cmd)
            return
        ctrl, reason = self.bridge.check_command(cmd.data)
        if reason:
            self.reject(reason, cmd)  # keep waiting for a good answer to this state
            return
        if self.paused:
            self.held, self.awaiting = ctrl, False  # applied on resume
            return
        if self.flow.full(self.bridge.index, self.clock()):
            self.held, self.awaiting = ctrl, False  # applied once the slow consumer caught up
            self.hold_since = self.clock()
            self.bridge.counters['ack_holds'] += 1
            return
        self.apply(ctrl)  # steps; commands queued meanwhile are refused before the next state goes out

    # ------------------------------------------------------------------------------------ flow control
    def on_ack(self, key, value):
        err = self.flow.on_ack(key, value, self.clock(), self.bridge.index)
        if err:
            self.bridge.counters['bad_acks'] += 1
            if self.throttle.ready('bad_ack'):
                self.out.log('warn', f'transitions_ack: ignored {key!r}={value!r}: {err} '
                                     f'[{self.bridge.counters["bad_acks"]} so far]')
            return
        self.release_held()

    def release_held(self):
        """Lockstep: apply the held answer once neither a pause nor a slow consumer holds it."""
        now = self.clock()
        if self.flow.consumers and not self.out.ack_publishers():
            self.flow.forget()  # every acknowledging consumer left the graph
        full = self.flow.full(self.bridge.index, now)
        for key in self.flow.expired:
            self.bridge.counters['ack_expired'] += 1
            self.out.log('warn', f'transitions consumer {key} left or sent no acknowledgement for '
                                 f'{self.flow.timeout:g}s: no longer waiting for it')
        self.flow.expired.clear()
        if not self.lockstep or self.held is None or self.paused or full:
            return
        if self.hold_since is not None:
            self.ack_hold_s += now - self.hold_since
            self.hold_since = None
        ctrl, self.held = self.held, None
        self.apply(ctrl)

    # ------------------------------------------------------------------------------------ timers
    def on_republish_tick(self):
        """Lockstep, every republish_period: republish the waiting state; count, warn and act on timeouts."""
        if not self.started or self.paused:
            return
        if self.held is not None:
            self.release_held()  # a consumer that timed out no longer holds us
            return
        now = self.clock()
        prm = self.params
        if self.awaiting and now - self.last_publish_wall >= 0.5 * prm.republish_period:
            self.publish_state(republish=True)
        if not self.awaiting or now - self.published_wall < prm.lockstep_timeout:
            return
        self.published_wall = now  # counted again (and warned, throttled) every lockstep_timeout of waiting
        c = self.bridge.counters
        if c['commands_received'] == 0 and now - self.started_wall < self.FIRST_COMMAND_GRACE_S:
            # start-up: a policy node takes seconds to import torch and load its actor; nothing timed out yet
            if not self.announced_wait:
                self.announced_wait = True
                self.out.log('info', f'lockstep: waiting for the first command on {self.command_topic} '
                                     f'({self.out.command_publishers()} publishers so far; the first state is '
                                     f'republished every {prm.republish_period:g}s, timeouts count from '
                                     f'{self.FIRST_COMMAND_GRACE_S:g}s on)')
            return
        c['lockstep_timeouts'] += 1
        if self.ending is not None:
            # nobody answered the terminal/reset-pending state: go on without that answer
            self.awaiting = False
            self.next_episode()
            return
        truncate = prm.on_lockstep_timeout == 'truncate'
        if self.throttle.ready('lockstep_timeout'):
            self.out.log('warn', f'lockstep: no command for {(self.wall_ns() - self.state_pub_ns) * 1e-9:.1f}s '
                                 f'(lockstep_timeout {prm.lockstep_timeout:g}s) at episode {self.bridge.episode} '
                                 f'step {self.bridge.step_in_episode}; '
                                 f'{"truncating" if truncate else "still waiting"} (republishing the state every '
                                 f'{prm.republish_period:g}s) [{c["lockstep_timeouts"]} so far]')
        if truncate and self.bridge.step_in_episode > 0:
            self.publish_episode('lockstep_timeout', truncated=True)
            self.awaiting = False
            self.pending_reset = True
            self.next_episode()

    def on_realtime_tick(self):
        """Step on a wall-clock schedule (one step per control period, zero-order hold of the command); the
        node hands over the commands that came since the last tick first.

        The timer wakes us about once per period; the schedule, not the wake-up, decides how many steps
        are due, so a late wake-up (a loaded CPU) is caught up with up to MAX_CATCHUP steps and the sim
        keeps real time; a longer stall drops the backlog (counted) and the real-time factor shows it."""
        now = self.clock()
        if not self.started or self.paused or (self.bridge.done and not self.params.auto_reset):
            self.rt_next = None
            return
        if self.rt_waiting:
            if now - self.last_publish_wall >= self.params.republish_period:
                self.publish_state(republish=True)  # a commander that joins later gets it too
            return
        if self.rt_next is None:
            self.rt_next = now
            self.rt_total = (now, self.bridge.counters['steps'])
        c = self.bridge.counters
        late = now - self.rt_next
        if late < -0.25 * self.period:
            return  # woke early: not due yet
        self.late_s.append(max(late, 0.0))
        if late > 0.5 * self.period:
            c['period_overruns'] += 1
            if self.throttle.ready('overrun'):
                self.out.log('warn', f'realtime: step {late * 1e3:.1f} ms late (period '
                                     f'{self.period * 1e3:.1f} ms) [{c["period_overruns"]} overruns]')
        due = min(self.MAX_CATCHUP, int(late / self.period) + 1)
        self.rt_next += due * self.period
        if now - self.rt_next > self.period:  # still behind: give up on the backlog
            skip = int((now - self.rt_next) / self.period)
            c['steps_dropped'] += skip
            self.rt_next += skip * self.period
        if self.flow.full(self.bridge.index, now) and self.throttle.ready('consumer_behind'):
            # real time cannot wait: say so before the consumer starts losing transitions
            self.out.log('warn', f'realtime: a transitions consumer is {self.flow.behind(self.bridge.index, now)} '
                                 f'behind (transitions_depth {self.params.transitions_depth}): it will lose '
                                 'transitions if it falls further')
        for _ in range(due):
            ctrl = self.held
            if ctrl is None or now - self.held_wall > self.params.command_timeout:
                if ctrl is not None:
                    c['command_timeouts'] += 1
                    if self.throttle.ready('command_timeout'):
                        self.out.log('warn', f'realtime: no command for {self.params.command_timeout:g}s: '
                                             f'applying zero effort [{c["command_timeouts"]} timed-out steps]')
                ctrl = self.bridge.zero_ctrl
                self.uncommanded += 1
            self.held_fresh = False
            self.step_and_publish(ctrl)
            self.rt_steps.append(self.clock())
            if self.bridge.done and not self.params.auto_reset:
                break

    def timing(self) -> dict:
        """The stepping figures of /diagnostics. Real-time factor = sim time stepped / wall time, over the steps
        of the last 2 s (measured at the steps, so a late diagnostics call does not distort it) and since
        stepping (re)started."""
        steps = self.rt_steps
        n = len(steps)
        if n > 2:
            self.rtf = (n - 1) * self.bridge.sim.dt / (steps[-1] - steps[0])
        if self.rt_total is not None and n:
            t0, s0 = self.rt_total
            if steps[-1] > t0:
                self.rtf_total = (self.bridge.counters['steps'] - s0 - 1) * self.bridge.sim.dt / (steps[-1] - t0)
        self.late_s = self.late_s[-1000:]
        late = np.array(self.late_s) if self.late_s else np.zeros(1)
        b = self.bridge
        return dict(episode=b.episode, step=b.step_in_episode, index=b.index, paused=int(self.paused),
                    held_for_consumer=int(self.hold_since is not None), ack_hold_s=round(self.ack_hold_s, 3),
                    consumers=len(self.flow.consumers), consumer_behind=self.flow.behind(b.index, self.clock()),
                    realtime_factor=self.rtf, realtime_factor_total=self.rtf_total,
                    waiting_for_commander=int(self.rt_waiting),
                    tick_late_p50_ms=float(np.percentile(late, 50) * 1e3), tick_late_max_ms=float(late.max() * 1e3))

    # ------------------------------------------------------------------------------------ services
    def reset(self) -> str:
        """The reset service: end the current episode (truncated) and start the next; its answer's message."""
        b = self.bridge
        if not self.started:
            self.paused = False
            self.start()
        else:
            if b.step_in_episode > 0 and not b.done:
                b.counters['resets_during_episode'] += 1
                self.out.log('warn', f'reset during episode {b.episode} at step {b.step_in_episode}: '
                                     'ending it as truncated')
                self.publish_episode('reset_service', truncated=True)
            self.held = None
            if self.lockstep and self.awaiting and not self.paused:
                # the current stamp's answer is still due: take it, then reset (one command per stamp)
                self.ending, self.pending_reset = 'reset', True
            else:
                self.awaiting = False
                self.pending_reset = True
                self.next_episode()
        if self.pending_reset:
            nxt = b.episode + 1
            return f'episode {nxt} (seed {episode_seed(b.seed, nxt)}) starts once the current state is answered'
        return f'episode {b.episode} started (seed {b.current_seed})'

    def pause(self) -> str:
        self.paused = True
        return f'paused at episode {self.bridge.episode} step {self.bridge.step_in_episode}'

    def resume(self) -> str:
        was = self.paused
        self.paused = False
        if not self.started and self.wait_for_consumers > 0:
            pass  # still waiting for consumers: on_wait_tick starts it (reset is the explicit override)
        elif not self.started:
            self.start()
        elif self.lockstep and self.held is not None:
            self.release_held()
        elif self.lockstep and self.awaiting:
            self.publish_state(republish=True)
        return ('resumed' if was else 'was not paused') + f' at episode {self.bridge.episode}'
