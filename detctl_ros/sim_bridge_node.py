"""sim_bridge: MuJoCo physics on ROS 2 topics, speaking what a ros2_control robot speaks.

    sim_bridge --ros-args -p env:=Hopper-v5 -p seed:=0 -p mode:=lockstep
    sim_bridge --ros-args -p model:=/path/robot.xml -p mode:=realtime -r __ns:=/env0

Topics (relative, so a namespace moves them; contract in docs/topics.md): joint_states, odom (floating
base only), observation_extras (observation values no joint/odom field carries, where the env has them),
effort_controller/commands (subscribed), transitions, transitions_ack (subscribed), episodes,
env_spec, /clock, /diagnostics.
Services: reset, pause, resume (std_srvs/Trigger).

Lockstep protocol: every published state stamp waits for exactly one command. The answer to a normal state
is applied for one step; the answer to a terminal state (or to the state current when reset was called) is
consumed without stepping, then the next episode's reset state is published. While waiting, the current
state is republished with the same stamp so late joiners get going. Flow control (sim_bridge/flow.py): while a
consumer of `transitions` that acknowledges on `transitions_ack` is `transitions_window` or more behind, the
answer is held (as when paused) and applied once it caught up, so a slow trainer loses nothing.
"""
import array
import collections
import json
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from detctl_ros import transition_msg
from detctl_ros.spin import init_with_stop_flag, spin, wall_timer
from sim_bridge import spec as S
from detctl_ros.publisher_gid import GidTaker
from sim_bridge.bridge import STOP_LABEL, Bridge, Sim, Throttle, answered_stamp, episode_seed
from sim_bridge.commander import CommanderGate
from sim_bridge.flow import AckWindow

# ros2_control's controllers and broadcasters use the default profile: reliable, keep-last 10, volatile.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = STATE_QOS
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TakenByTheNode(CallbackGroup):
    """The command subscription's group: the executor never takes from it. The node takes each command
    itself, with its publisher's GID (detctl_ros.publisher_gid), which rclpy's callbacks do not get."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


def _arr(values):
    """numpy float64 -> array('d') without a per-element Python loop (the message setter's fast path)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())


class SimBridgeNode(Node):

    def __init__(self, **node_kwargs):
        super().__init__('sim_bridge', **node_kwargs)
        ro = dict(read_only=True)
        self.declare_parameter('env', '', ParameterDescriptor(
            description='Gymnasium MuJoCo env id (e.g. Hopper-v5); exclusive with model', **ro))
        self.declare_parameter('model', '', ParameterDescriptor(
            description='path of a plain MJCF model (no reward); exclusive with env', **ro))
        self.declare_parameter('env_kwargs', '{}', ParameterDescriptor(
            description='JSON object of keyword arguments for gym.make', **ro))
        self.declare_parameter('seed', 0, ParameterDescriptor(
            description='episode k is reset with seed (k=0) or SeedSequence(seed, k)', **ro))
        self.declare_parameter('mode', 'lockstep', ParameterDescriptor(
            description="'lockstep' (step on each command) or 'realtime' (step on the wall clock)", **ro))
        self.declare_parameter('control_period', 0.0, ParameterDescriptor(
            description='seconds per control step; 0 = the env dt. Gymnasium envs always simulate dt per '
                        'step (realtime paces to control_period); MJCF models simulate control_period', **ro))
        self.declare_parameter('command_timeout', 0.5, ParameterDescriptor(
            description='realtime: seconds without a command before zero effort is applied',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)]))
        self.declare_parameter('lockstep_timeout', 1.0, ParameterDescriptor(
            description='lockstep: seconds without a command before a warning (and on_lockstep_timeout)',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)]))
        self.declare_parameter('on_lockstep_timeout', 'wait', ParameterDescriptor(
            description="lockstep timeout: 'wait' (keep waiting) or 'truncate' (end the episode, reset)"))
        self.declare_parameter('clock_skew_tolerance', 0.0, ParameterDescriptor(
            description='lockstep: a command whose DDS source timestamp is more than this (s) before the '
                        'current state was published is refused as stale (a burst); negative = no check '
                        '(consumers on other hosts with unsynchronised clocks)', **ro))
        self.declare_parameter('republish_period', 0.1, ParameterDescriptor(
            description='lockstep: republish the waiting state (same stamp) this often, seconds', **ro))
        self.declare_parameter('auto_reset', True, ParameterDescriptor(
            description='start the next episode when one ends (else wait for the reset service)', **ro))
        self.declare_parameter('max_episode_steps', 0, ParameterDescriptor(
            description='episode step limit (truncation); 0 = the env default (none for MJCF models)', **ro))
        self.declare_parameter('max_effort_factor', 10.0, ParameterDescriptor(
            description='commands beyond this x the effort limit are refused as absurd (smaller ones clamp)',
            **ro))
        self.declare_parameter('start_paused', False, ParameterDescriptor(
            description='start paused: no state until the resume service is called', **ro))
        self.declare_parameter('wait_for_consumers', 0, ParameterDescriptor(
            description='publish the first state only once this many transitions consumers (trainer_node, '
                        'detctl record) are matched and acknowledging, so one started first gets every '
                        'transition from index 0; 0 = start at once', **ro))
        self.declare_parameter('publish_extras', True, ParameterDescriptor(
            description='publish observation_extras (the observation elements no joint_states/odom field '
                        'carries, e.g. Humanoid\'s com inertia/velocity and contact forces) with each state, so '
                        'an actor trained on the full Gymnasium observation can be served; only for envs that '
                        'have such elements', **ro))
        self.declare_parameter('publish_clock', True, ParameterDescriptor(
            description='publish sim time on clock_topic', **ro))
        self.declare_parameter('clock_topic', '/clock', ParameterDescriptor(
            description="clock topic; use a relative name ('clock') for several bridges in namespaces", **ro))
        self.declare_parameter('odom_frame', 'odom', ParameterDescriptor(description='odom header.frame_id', **ro))
        self.declare_parameter('base_frame', 'base_link', ParameterDescriptor(
            description='odom child_frame_id (the twist is expressed in it, REP 105)', **ro))
        self.declare_parameter('transitions_depth', 1000, ParameterDescriptor(
            description='keep-last depth of the transitions publisher: how far DDS can repair a lost sample', **ro))
        self.declare_parameter('transitions_window', 500, ParameterDescriptor(
            description='lockstep: hold the next step while a consumer acknowledging on transitions_ack is this '
                        'many transitions behind (< transitions_depth, so it loses nothing); 0 = never hold', **ro))
        self.declare_parameter('ack_timeout', 10.0, ParameterDescriptor(
            description='seconds without an acknowledgement after which a consumer no longer holds the bridge '
                        '(one that exits stops holding at once)', **ro))
        self.declare_parameter('diagnostics_period', 1.0, ParameterDescriptor(
            description='seconds between /diagnostics messages', **ro))
        self.declare_parameter('wait_for_commander', True, ParameterDescriptor(
            description='realtime: hold the first state (republished, zero effort, no step) until a commander '
                        'has answered it, so a policy that takes seconds to load drives every episode from its '
                        'first step (lockstep always waits for answers)', **ro))
        self.declare_parameter('commander', '', ParameterDescriptor(
            description='node whose effort commands are applied (a name, or /namespace/name); empty = the first '
                        'publisher matched. Commands of any other publisher are refused, counted and logged', **ro))
        p = lambda name: self.get_parameter(name).value  # noqa: E731

        self.mode = p('mode')
        if self.mode not in ('lockstep', 'realtime'):
            raise S.SpecError(f"mode must be 'lockstep' or 'realtime', not {self.mode!r}")
        try:
            env_kwargs = json.loads(p('env_kwargs') or '{}')
        except json.JSONDecodeError as e:
            raise S.SpecError(f'env_kwargs is not JSON: {e}') from e
        if not isinstance(env_kwargs, dict):
            raise S.SpecError('env_kwargs must be a JSON object')
        self.sim = Sim(env_id=p('env'), model_path=p('model'), env_kwargs=env_kwargs,
                       control_period=p('control_period'), max_episode_steps=p('max_episode_steps'))
        # declared now: its default (the actuated joints in actuator order) comes from the model
        self.declare_parameter('joints', list(self.sim.action_map.joints), ParameterDescriptor(
            description='command order of effort_controller/commands (a permutation of the actuated joints)',
            **ro))
        self.bridge = Bridge(self.sim, seed=p('seed'), command_joints=p('joints'),
                             max_effort_factor=p('max_effort_factor'))
        self.period = p('control_period') or self.sim.dt
        window, depth = p('transitions_window'), p('transitions_depth')
        if depth < 1:
            raise S.SpecError(f'transitions_depth must be >= 1, not {depth}')
        if window >= depth:
            raise S.SpecError(f'transitions_window ({window}) must be below transitions_depth ({depth}): a '
                              'consumer that far behind could lose samples DDS can no longer repair')
        try:
            self.flow = AckWindow(window, p('ack_timeout'))
        except ValueError as e:
            raise S.SpecError(str(e)) from e
        self.command_timeout = p('command_timeout')
        self.lockstep_timeout = p('lockstep_timeout')
        self.on_lockstep_timeout = p('on_lockstep_timeout')
        self.republish_period = p('republish_period')
        tol = p('clock_skew_tolerance')
        self.stale_tolerance_ns = int(tol * 1e9) if tol >= 0 else -1
        self.state_pub_ns = 0
        self.auto_reset = p('auto_reset')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.throttle = Throttle(1.0)
        self.announced_wait = False  # the start-up "waiting for the first command" line was logged
        self.started_wall = 0.0       # monotonic time of the first state
        c = self.bridge.counters
        c.update(terminal_answers=0, discarded_answers=0, ack_holds=0, ack_expired=0, bad_acks=0,
                 other_commander=0, commands_superseded=0)
        self.ack_hold_s = 0.0     # lockstep: wall time spent holding for slow consumers
        self.hold_since = None    # when the current hold began (None = not holding for a consumer)

        # publishers / subscriptions / services. env_spec first: discovery announces a node's endpoints in
        # creation order, so a policy that hears our states already knows an env_spec is coming (it waits for
        # it rather than command in its own joint order)
        self.pub_spec = self.create_publisher(String, 'env_spec', LATCHED_QOS)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.pub_odom = self.create_publisher(Odometry, 'odom', STATE_QOS) if self.sim.has_base else None
        self.pub_clock = self.create_publisher(Clock, p('clock_topic'), STATE_QOS) if p('publish_clock') else None
        # positions of the observation's simulator-only elements in the env's observation vector
        self.extra_index = S.ObservationBuilder(self.sim.observation_spec).extra_index
        self.pub_extras = (self.create_publisher(Float64MultiArray, 'observation_extras', STATE_QOS)
                           if p('publish_extras') and len(self.extra_index) else None)
        self.pub_transitions = self.create_publisher(
            Float64MultiArray, 'transitions',
            QoSProfile(depth=p('transitions_depth'), reliability=ReliabilityPolicy.RELIABLE))
        self.pub_episodes = self.create_publisher(String, 'episodes', QoSProfile(depth=100))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', QoSProfile(depth=10))
        self.sub_cmd = self.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                                self.on_command, COMMAND_QOS, callback_group=TakenByTheNode())
        self.commands = GidTaker(self.sub_cmd)
        self.gate = CommanderGate(p('commander'))
        self.graph_looked = -1e18  # monotonic time of the last look at the command topic's publishers
        self.warned_ambiguous = False
        if not self.commands.identifies:
            self.get_logger().warn(f'commands cannot be told apart by publisher ({self.commands.why_not}): every '
                                   'publisher on the command topic is obeyed')
        self.sub_ack = self.create_subscription(KeyValue, 'transitions_ack', self.on_ack, transition_msg.ACK_QOS)
        self.create_service(Trigger, 'reset', self.on_reset)
        self.create_service(Trigger, 'pause', self.on_pause)
        self.create_service(Trigger, 'resume', self.on_resume)

        # messages built once; the hot path only fills numbers in
        self.msg_joints = JointState()
        self.msg_joints.name = list(self.sim.joint_names)
        self.msg_odom = Odometry()
        self.msg_odom.header.frame_id = p('odom_frame')
        self.msg_odom.child_frame_id = p('base_frame')
        self.msg_clock = Clock()
        self.msg_extras = transition_msg.make_extras_msg(len(self.extra_index))
        obs_dim = int(self.sim.observation_spec['dim'])
        self.msg_transition = transition_msg.make_transition_msg(obs_dim, self.sim.nu)
        # this process's id on the transition stream: consumers tell a restart from old data by it
        self.session = transition_msg.new_session()

        # stepping state
        self.started = False      # first state published
        self.paused = bool(p('start_paused'))
        self.awaiting = False     # lockstep: the current stamp has not been answered yet
        self.ending = None        # lockstep: the next answer ends the episode (reason) instead of stepping
        self.pending_reset = False  # a reset was asked for (service / lockstep timeout) and is not done yet
        self.held = None          # lockstep: answer kept while paused; realtime: latest command (ZOH)
        self.held_wall = -1e18
        self.published_wall = 0.0  # wall time of the current stamp's first publish (or last timeout)
        self.last_publish_wall = 0.0
        self.held_fresh = False   # realtime: the held command has not been applied by a step yet
        self.wait_for_commander = self.mode == 'realtime' and bool(p('wait_for_commander'))
        self.rt_waiting = False   # realtime: the first state waits for the commander's answer
        self.uncommanded = 0      # steps of this episode applied with zero effort for lack of a command
        self.rt_next = None       # realtime: wall-clock time the next step is due
        # realtime: monotonic time of each step over the last 2 s, for the real-time factor
        self.rt_steps = collections.deque(maxlen=max(3, int(round(2.0 / self.period)) + 1))
        self.rt_total = None      # realtime: (wall, steps) at the start of stepping, for the overall factor
        self.rtf = self.rtf_total = float('nan')
        self.late_s = []  # realtime: lateness of each tick (s), for the period report

        self._publish_spec(env_kwargs)
        if self.mode == 'lockstep':
            wall_timer(self, self.republish_period, self.on_republish_tick)
        else:
            wall_timer(self, self.period, self.on_realtime_tick)
        wall_timer(self, p('diagnostics_period'), self.publish_diagnostics)
        wall_timer(self, self.GRAPH_PERIOD_S, self.look_at_graph)
        self.get_logger().info(
            f'{self.sim.name}: {self.mode}, dt={self.sim.dt:g}s, period={self.period:g}s, '
            f'joints={self.sim.joint_names}, commands={self.bridge.command_joints}, seed={self.bridge.seed}, '
            f'session={self.session}'
            + (', paused' if self.paused else ''))
        self.wait_for_consumers = int(p('wait_for_consumers'))
        if self.wait_for_consumers > 0:
            self.get_logger().info(f'waiting for {self.wait_for_consumers} transitions consumer(s) before the '
                                   'first state (wait_for_consumers)')
            self.wait_since = time.monotonic()
            self.wait_timer = wall_timer(self, 0.05, self.on_wait_tick)
        elif not self.paused:
            self.start()

    def consumers_ready(self):
        # both directions of discovery: our writer matched their readers, and they acknowledge (a consumer
        # acknowledges once its reader matched our writer: transition_msg.Acknowledger)
        n = self.wait_for_consumers
        return self.flow.live(time.monotonic()) >= n and self.pub_transitions.get_subscription_count() >= n

    def on_wait_tick(self):
        if self.started:  # the reset service started us meanwhile
            self.wait_timer.cancel()
            return
        if self.paused or not self.consumers_ready():
            return
        self.wait_timer.cancel()
        self.get_logger().info(f'{len(self.flow.consumers)} transitions consumer(s) after '
                               f'{time.monotonic() - self.wait_since:.2f} s: starting')
        self.start()

    # ------------------------------------------------------------------------------------ params
    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name == 'on_lockstep_timeout' and prm.value not in ('wait', 'truncate'):
                return SetParametersResult(successful=False, reason="on_lockstep_timeout: 'wait' or 'truncate'")
        for prm in params:
            if prm.name in ('command_timeout', 'lockstep_timeout', 'on_lockstep_timeout'):
                setattr(self, prm.name, prm.value)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------------ publishing
    def _publish_spec(self, env_kwargs):
        doc = {'env': self.sim.name if self.sim.env is not None else '', 'model': '' if self.sim.env else
               self.sim.name, 'env_kwargs': env_kwargs, 'seed': self.bridge.seed, 'mode': self.mode,
               'dt': self.sim.dt, 'control_period': self.period,
               'max_episode_steps': self.sim.max_episode_steps, 'joint_states': self.sim.joint_names,
               'command_joints': self.bridge.command_joints, 'transition_fields': list(transition_msg.FIELDS),
               'session': self.session, 'observation_extras': self.pub_extras is not None,
               'observation_labels': S.observation_labels(self.sim.observation_spec), **self.sim.spec}
        self.pub_spec.publish(String(data=json.dumps(doc)))

    def publish_state(self, republish=False):
        if not republish:
            self.state_pub_ns = time.time_ns()  # before the first byte goes out: answers are written later
        sec, nsec = self.bridge.stamp
        pos, vel, eff = self.sim.read_joints()
        if self.pub_extras is not None:  # first: a policy then has them when the state arrives
            transition_msg.pack_extras_into(self.msg_extras, self.bridge.obs[self.extra_index],
                                            sec * 1_000_000_000 + nsec)
            self.pub_extras.publish(self.msg_extras)
        if self.pub_odom is not None:
            base = self.sim.read_base()
            o = self.msg_odom
            o.header.stamp.sec, o.header.stamp.nanosec = sec, nsec
            pp, q = o.pose.pose.position, o.pose.pose.orientation
            pp.x, pp.y, pp.z = (float(v) for v in base['position'])
            q.w, q.x, q.y, q.z = (float(v) for v in base['orientation'])
            tl, ta = o.twist.twist.linear, o.twist.twist.angular
            tl.x, tl.y, tl.z = (float(v) for v in base['linear'])
            ta.x, ta.y, ta.z = (float(v) for v in base['angular'])
            self.pub_odom.publish(o)
        m = self.msg_joints
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.position, m.velocity, m.effort = _arr(pos), _arr(vel), _arr(eff)
        self.pub_joints.publish(m)
        now = time.monotonic()
        self.last_publish_wall = now
        if republish:
            self.bridge.counters['republished'] += 1
            return
        self.published_wall = now
        # no reader matched (volatile QoS): nobody could receive it, so skip the serialisation
        if self.pub_clock is not None and self.pub_clock.get_subscription_count():
            self.msg_clock.clock.sec, self.msg_clock.clock.nanosec = sec, nsec
            self.pub_clock.publish(self.msg_clock)

    def publish_transition(self, tr):
        if not self.pub_transitions.get_subscription_count():
            return
        transition_msg.pack_into(self.msg_transition, tr['obs'], tr['action'], tr['reward'], tr['next_obs'],
                                 tr['terminated'], tr['truncated'], tr['episode'], tr['step'], tr['index'],
                                 tr['stamp_ns'], self.session)
        self.pub_transitions.publish(self.msg_transition)

    def publish_episode(self, reason, terminated=False, truncated=False):
        summary = self.bridge.episode_summary(reason, terminated, truncated)
        # realtime: steps given zero effort because no command was there (0 = the commander drove all of it)
        summary['uncommanded_steps'] = self.uncommanded
        self.uncommanded = 0
        self.pub_episodes.publish(String(data=json.dumps(summary)))
        self.get_logger().info(
            f"episode {summary['episode']} ended ({reason}): return {summary['return']:.3f}, "
            f"length {summary['length']}")

    # ------------------------------------------------------------------------------------ episodes
    def start(self):
        self.bridge.start_episode()
        self.started, self.started_wall = True, time.monotonic()
        self.rt_waiting = self.wait_for_commander
        if self.rt_waiting:
            self.get_logger().info(f'realtime: holding the first state until a commander answers it on '
                                   f'{self.sub_cmd.topic_name} (wait_for_commander; republished every '
                                   f'{self.republish_period:g}s, no step until then)')
        self.publish_state()
        self.awaiting = True

    def next_episode(self):
        self.ending = None
        self.held = None
        if self.bridge.done and not self.auto_reset and not self.pending_reset:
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
        if self.mode == 'lockstep':
            # anything that arrived while stepping was sent before the new state existed: a burst
            for m, _ in self._drain():
                self.bridge.counters['commands_received'] += 1
                self.reject('burst', m)
        self.publish_state()
        self.publish_transition(tr)
        if tr['terminated'] or tr['truncated']:
            self.publish_episode('env', tr['terminated'], tr['truncated'])
            if self.mode == 'lockstep':
                self.ending = 'env'  # the terminal stamp is answered too; then the reset state follows
                self.awaiting = True
            elif self.auto_reset:
                self.bridge.start_episode()
                self.publish_state()
        elif self.mode == 'lockstep':
            self.awaiting = True

    # ------------------------------------------------------------------------------------ commands
    def reject(self, reason, msg):
        data = msg.data
        if reason in ('burst', 'episode_over') and msg.layout.dim and msg.layout.dim[0].label == STOP_LABEL:
            # a policy's labelled stop after its last answer: the lockstep sim holds either way; noted, not refused
            self.bridge.counters['stop_commands'] += 1
            self.get_logger().info(f'a policy stopped (its zero-effort stop command came after its last answer): '
                                   f'holding at episode {self.bridge.episode} step {self.bridge.step_in_episode}')
            return
        self.bridge.counters[reason] += 1
        if self.throttle.ready(reason):
            more = self.throttle.take_suppressed(reason)
            self.get_logger().warn(
                f'refused: {self.bridge.describe_reject(reason, data)} '
                f'[{self.bridge.counters[reason]} so far{f", {more} not logged" if more else ""}]')

    def _drain(self):
        """(msg, info) of every command queued. Lockstep: those behind the one being applied were sent for
        the same state (a burst), taken before the next state goes out so none answers it; realtime: all that
        came since the last step (the newest is held)."""
        out = []
        while True:
            got = self.commands.take()
            if got is None:
                return out
            out.append(got)

    GRAPH_PERIOD_S = 0.25  # how often the command topic's publishers are looked up (and at an unknown GID)

    def look_at_graph(self):
        now = time.monotonic()
        if now - self.graph_looked < 0.05:
            return
        self.graph_looked = now
        pubs = [(bytes(i.endpoint_gid), '%s/%s' % (i.node_namespace.rstrip('/'), i.node_name))
                for i in self.get_publishers_info_by_topic(self.sub_cmd.topic_name)]
        self.gate.update(pubs)
        self._log_gate()
        if self.gate.ambiguous(self.commands.identifies) and not self.warned_ambiguous:
            self.warned_ambiguous = True
            self.get_logger().warn(f'{len(pubs)} publishers on {self.sub_cmd.topic_name} and no way to tell their '
                                   f'commands apart ({self.commands.why_not}): all are applied')

    def _log_gate(self):
        for line in self.gate.events:
            self.get_logger().warn(line) if line.startswith(('refusing', 'another')) else self.get_logger().info(line)
        self.gate.events.clear()

    def _from_commander(self, info):
        """Is this command from the commander (CommanderGate)? Others are counted and logged once each."""
        gid = info.get('publisher_gid') if info else None
        verdict = self.gate.admit(gid)
        if verdict == 'unknown':
            self.look_at_graph()
            verdict = self.gate.admit(gid)
            if verdict == 'unknown':
                verdict = 'commander' if self.gate.admit_unknown(gid) else 'other'
        if self.gate.events:
            self._log_gate()
        if verdict == 'other':
            self.bridge.counters['other_commander'] += 1
            return False
        return True

    def _stale(self, info):
        """Lockstep: was this command written before the current state was published? Then it cannot be
        an answer to it (a burst, or a late answer to an earlier state). DDS source timestamps and our
        publish time are the same system clock on one host; across hosts allow `clock_skew_tolerance`."""
        if info is None or self.stale_tolerance_ns < 0:
            return False
        src = info.get('source_timestamp') or 0
        return 0 < src < self.state_pub_ns - self.stale_tolerance_ns

    def on_command(self, msg, info):
        self.bridge.counters['commands_received'] += 1
        data = msg.data
        if not self._from_commander(info):
            return
        if not self.started:
            self.reject('before_first_state', msg)
            return
        if self.mode == 'realtime':
            ctrl, reason = self.bridge.check_command(data)
            if reason:
                self.reject(reason, msg)
                return
            now = time.monotonic()
            if self.rt_waiting:
                if self._stale(info):
                    self.reject('before_first_state', msg)  # written before the first state: no answer to it
                    return
                self.rt_waiting = False
                who = self.gate.node_of(self.gate.commander) if self.gate.commander else 'a commander'
                self.get_logger().info(f'realtime: {who} answered the first state after '
                                       f'{now - self.started_wall:.2f}s: stepping')
            if self.held_fresh:
                # replaced before a step used it: the zero-order hold applies the newest (a commander faster
                # than the control period, or catch-up steps); counted, not refused
                self.bridge.counters['commands_superseded'] += 1
            self.held, self.held_wall, self.held_fresh = ctrl, now, True
            return
        if self._stale(info):
            self.reject('burst', msg)  # written before the current state existed: not its answer
            return
        if msg.layout.dim and answered_stamp(msg.layout.dim[0].label) not in (None, self.bridge.stamp_ns):
            self.reject('stale_resend', msg)  # a policy's resend for a state we already stepped past
            return
        if not self.awaiting:
            if self.paused and self.held is not None:
                self.reject('while_paused_extra', msg)
            else:
                self.reject('episode_over' if self.bridge.done and self.ending is None else 'burst', msg)
            return
        ctrl, reason = self.bridge.check_command(data)
        if reason:
            self.reject(reason, msg)  # keep waiting for a good answer to this state
            return
        if self.paused:
            self.held, self.awaiting = ctrl, False  # applied on resume
            return
        if self.flow.full(self.bridge.index, time.monotonic()):
            self.held, self.awaiting = ctrl, False  # applied once the slow consumer caught up
            self.hold_since = time.monotonic()
            self.bridge.counters['ack_holds'] += 1
            return
        self.apply(ctrl)  # steps; commands queued meanwhile are refused before the next state goes out

    def on_ack(self, msg):
        err = self.flow.on_ack(msg.key, msg.value, time.monotonic())
        if err:
            self.bridge.counters['bad_acks'] += 1
            if self.throttle.ready('bad_ack'):
                self.get_logger().warn(f'transitions_ack: ignored {msg.key!r}={msg.value!r}: {err} '
                                       f'[{self.bridge.counters["bad_acks"]} so far]')
            return
        self.release_held()

    def release_held(self):
        """Lockstep: apply the held answer once neither a pause nor a slow consumer holds it."""
        now = time.monotonic()
        if self.flow.consumers and not self.sub_ack.get_publisher_count():
            self.flow.forget()  # every acknowledging consumer left the graph
        full = self.flow.full(self.bridge.index, now)
        for key in self.flow.expired:
            self.bridge.counters['ack_expired'] += 1
            self.get_logger().warn(f'transitions consumer {key} left or sent no acknowledgement for '
                                   f'{self.flow.timeout:g}s: no longer waiting for it')
        self.flow.expired.clear()
        if self.mode != 'lockstep' or self.held is None or self.paused or full:
            return
        if self.hold_since is not None:
            self.ack_hold_s += now - self.hold_since
            self.hold_since = None
        ctrl, self.held = self.held, None
        self.apply(ctrl)

    # ------------------------------------------------------------------------------------ timers
    def on_republish_tick(self):
        if not self.started or self.paused:
            return
        if self.held is not None:
            self.release_held()  # a consumer that timed out no longer holds us
            return
        now = time.monotonic()
        if self.awaiting and now - self.last_publish_wall >= 0.5 * self.republish_period:
            self.publish_state(republish=True)
        if not self.awaiting or now - self.published_wall < self.lockstep_timeout:
            return
        self.published_wall = now  # counted again (and warned, throttled) every lockstep_timeout of waiting
        c = self.bridge.counters
        if c['commands_received'] == 0 and now - self.started_wall < self.FIRST_COMMAND_GRACE_S:
            # start-up: a policy node takes seconds to import torch and load its actor; nothing timed out yet
            if not self.announced_wait:
                self.announced_wait = True
                self.get_logger().info(
                    f'lockstep: waiting for the first command on {self.sub_cmd.topic_name} '
                    f'({self.sub_cmd.get_publisher_count()} publishers so far; the first state is republished every '
                    f'{self.republish_period:g}s, timeouts count from {self.FIRST_COMMAND_GRACE_S:g}s on)')
            return
        c['lockstep_timeouts'] += 1
        if self.ending is not None:
            # nobody answered the terminal/reset-pending state: go on without that answer
            self.awaiting = False
            self.next_episode()
            return
        if self.throttle.ready('lockstep_timeout'):
            self.get_logger().warn(
                f'lockstep: no command for {(time.time_ns() - self.state_pub_ns) * 1e-9:.1f}s (lockstep_timeout '
                f'{self.lockstep_timeout:g}s) at episode {self.bridge.episode} step '
                f'{self.bridge.step_in_episode}; {"truncating" if self.on_lockstep_timeout == "truncate" else "still waiting"} '
                f'(republishing the state every {self.republish_period:g}s) [{c["lockstep_timeouts"]} so far]')
        if self.on_lockstep_timeout == 'truncate' and self.bridge.step_in_episode > 0:
            self.publish_episode('lockstep_timeout', truncated=True)
            self.awaiting = False
            self.pending_reset = True
            self.next_episode()

    FIRST_COMMAND_GRACE_S = 10.0  # lockstep: the first state's wait is start-up, not a timeout, this long
    MAX_CATCHUP = 10  # realtime: steps run back to back when ticks come late, before the backlog is dropped

    def on_realtime_tick(self):
        """Step on a wall-clock schedule (one step per control period, zero-order hold of the command).

        The timer wakes us about once per period; the schedule, not the wake-up, decides how many steps
        are due, so a late wake-up (a loaded CPU) is caught up with up to MAX_CATCHUP steps and the sim
        keeps real time; a longer stall drops the backlog (counted) and the real-time factor shows it."""
        for got in self._drain():  # the commands since the last tick: the newest is held
            self.on_command(*got)
        now = time.monotonic()
        if not self.started or self.paused or (self.bridge.done and not self.auto_reset):
            self.rt_next = None
            return
        if self.rt_waiting:
            if now - self.last_publish_wall >= self.republish_period:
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
                self.get_logger().warn(f'realtime: step {late * 1e3:.1f} ms late (period '
                                       f'{self.period * 1e3:.1f} ms) [{c["period_overruns"]} overruns]')
        due = min(self.MAX_CATCHUP, int(late / self.period) + 1)
        self.rt_next += due * self.period
        if now - self.rt_next > self.period:  # still behind: give up on the backlog
            skip = int((now - self.rt_next) / self.period)
            c['steps_dropped'] += skip
            self.rt_next += skip * self.period
        if self.flow.full(self.bridge.index, now) and self.throttle.ready('consumer_behind'):
            # real time cannot wait: say so before the consumer starts losing transitions
            self.get_logger().warn(f'realtime: a transitions consumer is {self.flow.behind(self.bridge.index, now)} '
                                   'behind (transitions_depth %d): it will lose transitions if it falls further'
                                   % self.get_parameter('transitions_depth').value)
        for _ in range(due):
            ctrl = self.held
            if ctrl is None or now - self.held_wall > self.command_timeout:
                if ctrl is not None:
                    c['command_timeouts'] += 1
                    if self.throttle.ready('command_timeout'):
                        self.get_logger().warn(f'realtime: no command for {self.command_timeout:g}s: applying '
                                               f'zero effort [{c["command_timeouts"]} timed-out steps]')
                ctrl = self.bridge.zero_ctrl
                self.uncommanded += 1
            self.held_fresh = False
            self.step_and_publish(ctrl)
            self.rt_steps.append(time.monotonic())
            if self.bridge.done and not self.auto_reset:
                break

    def publish_diagnostics(self):
        # real-time factor = sim time stepped / wall time, over the steps of the last 2 s (measured at
        # the steps, so a late diagnostics callback does not distort it) and since stepping (re)started
        steps = self.rt_steps
        n = len(steps)
        if n > 2:
            self.rtf = (n - 1) * self.sim.dt / (steps[-1] - steps[0])
        if self.rt_total is not None and n:
            t0, s0 = self.rt_total
            if steps[-1] > t0:
                self.rtf_total = (self.bridge.counters['steps'] - s0 - 1) * self.sim.dt / (steps[-1] - t0)
        late = np.array(self.late_s[-1000:]) if self.late_s else np.zeros(1)
        self.late_s = self.late_s[-1000:]
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=f'{self.get_fully_qualified_name()}',
                              hardware_id=self.sim.name, message=f'{self.mode} episode {self.bridge.episode}')
        if self.paused:
            st.message += ' (paused)'
        vals = dict(self.bridge.counters)
        vals.update(episode=self.bridge.episode, step=self.bridge.step_in_episode, index=self.bridge.index,
                    paused=int(self.paused), held_for_consumer=int(self.hold_since is not None),
                    ack_hold_s=round(self.ack_hold_s, 3), consumers=len(self.flow.consumers),
                    consumer_behind=self.flow.behind(self.bridge.index, time.monotonic()), realtime_factor=self.rtf, realtime_factor_total=self.rtf_total,
                    commander=self.gate.node_of(self.gate.commander) if self.gate.commander else '',
                    command_publishers=len(self.gate.publishers), publisher_identity=int(self.commands.identifies),
                    waiting_for_commander=int(self.rt_waiting),
                    tick_late_p50_ms=float(np.percentile(late, 50) * 1e3),
                    tick_late_max_ms=float(late.max() * 1e3))
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        if any(self.bridge.counters[r] for r in ('wrong_length', 'non_finite', 'absurd_magnitude', 'empty',
                                                 'other_commander')) or self.gate.ambiguous(self.commands.identifies):
            st.level = DiagnosticStatus.WARN
        msg = DiagnosticArray(status=[st])
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.bridge.stamp
        self.pub_diag.publish(msg)
        if self.mode == 'realtime' and n:
            self.get_logger().info(f'realtime factor {self.rtf:.3f} (overall {self.rtf_total:.3f}), overruns '
                                   f'{self.bridge.counters["period_overruns"]}, dropped '
                                   f'{self.bridge.counters["steps_dropped"]}',
                                   throttle_duration_sec=10.0)

    # ------------------------------------------------------------------------------------ services
    def on_reset(self, request, response):
        b = self.bridge
        if not self.started:
            self.paused = False
            self.start()
        else:
            if b.step_in_episode > 0 and not b.done:
                b.counters['resets_during_episode'] += 1
                self.get_logger().warn(f'reset during episode {b.episode} at step {b.step_in_episode}: '
                                       'ending it as truncated')
                self.publish_episode('reset_service', truncated=True)
            self.held = None
            if self.mode == 'lockstep' and self.awaiting and not self.paused:
                # the current stamp's answer is still due: take it, then reset (one command per stamp)
                self.ending, self.pending_reset = 'reset', True
            else:
                self.awaiting = False
                self.pending_reset = True
                self.next_episode()
        response.success = True
        if self.pending_reset:
            nxt = b.episode + 1
            response.message = (f'episode {nxt} (seed {episode_seed(b.seed, nxt)}) starts once the current '
                                'state is answered')
        else:
            response.message = f'episode {b.episode} started (seed {b.current_seed})'
        return response

    def on_pause(self, request, response):
        self.paused = True
        response.success, response.message = True, f'paused at episode {self.bridge.episode} step {self.bridge.step_in_episode}'
        return response

    def on_resume(self, request, response):
        was = self.paused
        self.paused = False
        if not self.started and self.wait_for_consumers > 0:
            pass  # still waiting for consumers: on_wait_tick starts it (reset is the explicit override)
        elif not self.started:
            self.start()
        elif self.mode == 'lockstep' and self.held is not None:
            self.release_held()
        elif self.mode == 'lockstep' and self.awaiting:
            self.publish_state(republish=True)
        response.success = True
        response.message = ('resumed' if was else 'was not paused') + f' at episode {self.bridge.episode}'
        return response


def spin_lockstep(node, executor, stop=(), also=(), slow_period=0.02):
    """Lockstep main loop: wake on the command subscription alone, hand everything else to the executor.

    Why: rclpy's executor rebuilds a wait set of every entity of the node on each wake (services,
    parameter services, timers, QoS event handlers): ~150 us of CPU per step here, more than the physics.
    detctl_ros.spin's wait-set loop waits on the command subscription only, runs on_command (with the
    message info, for the staleness check) as soon as a command arrives, and gives the executor a turn
    (services, timers: republish, diagnostics) when idle and at least every `slow_period` seconds.
    `also`: hot subscriptions of other nodes in this process (sim_policy composes the policy this way).
    """
    spin(node, executor, 'waitset', [(node.sub_cmd, node.on_command, True, node.commands.take),
                                     (node.sub_ack, node.on_ack), *also],
         stop, slow_period,
         slow_period)


def main(args=None):
    stop = init_with_stop_flag(args)  # SIGINT/SIGTERM end the loop; the node is destroyed in order
    try:
        node = SimBridgeNode()
    except S.SpecError as e:
        # clear error at start, non-zero exit (bad model file, unknown env, bad parameters)
        print(f'sim_bridge: error: {e}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if node.mode == 'lockstep':
            spin_lockstep(node, executor, stop)
        else:
            spin(node, executor, 'single', [], stop)
        if stop:
            node.get_logger().info('stopping (signal %d) at episode %d' % (stop[0], node.bridge.episode))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
