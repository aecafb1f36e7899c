"""sim_bridge: MuJoCo physics on ROS 2 topics, speaking what a ros2_control robot speaks.

    sim_bridge --ros-args -p env:=Hopper-v5 -p seed:=0 -p mode:=lockstep
    sim_bridge --ros-args -p model:=/path/robot.xml -p mode:=realtime -r __ns:=/env0

Topics (relative, so a namespace moves them; contract in docs/topics.md): joint_states, odom (floating
base only), observation_extras (observation values no joint/odom field carries, where the env has them),
effort_controller/commands (subscribed), transitions, transitions_ack (subscribed), episodes,
env_spec, /clock, /diagnostics.
Services: reset, pause, resume (std_srvs/Trigger).

The stepping state machine (lockstep and realtime: when a state is published, answered, held, stepped,
timed out or refused) is sim_bridge/stepping.py, the physics and command checks sim_bridge/bridge.py, flow
control sim_bridge/flow.py, the commander choice sim_bridge/commander.py; this node converts messages at the
edge and wires ROS entities.
"""
import array
import json
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from detctl_ros import transition_msg
from detctl_ros.params import ParamError
from detctl_ros.publisher_gid import GidTaker
from detctl_ros.sim_bridge_params import SIM_BRIDGE_PARAMS
from detctl_ros.spin import init_with_stop_flag, spin, wall_timer
from sim_bridge import spec as S
from sim_bridge.bridge import Bridge, Sim
from sim_bridge.commander import CommanderGate
from sim_bridge.stepping import Command, Stepper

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
    """The bridge's ROS side: declares its parameters, wires publishers, subscriptions, services and timers to
    a Stepper, and converts between messages and what the Stepper and Bridge take and give (its Outputs)."""

    FIRST_COMMAND_GRACE_S = Stepper.FIRST_COMMAND_GRACE_S
    GRAPH_PERIOD_S = 0.25  # how often the command topic's publishers are looked up (and at an unknown GID)

    def __init__(self, **node_kwargs):
        super().__init__('sim_bridge', **node_kwargs)
        # 'joints' is declared once the model is loaded: its default (the actuated joints in actuator order)
        # comes from it
        SIM_BRIDGE_PARAMS.declare(self, names=[n for n in SIM_BRIDGE_PARAMS.names if n != 'joints'])
        prm = SIM_BRIDGE_PARAMS.read(self, undeclared={'joints': ['']})
        self.mode = prm.mode
        try:
            env_kwargs = json.loads(prm.env_kwargs or '{}')
        except json.JSONDecodeError as e:
            raise S.SpecError(f'env_kwargs is not JSON: {e}') from e
        if not isinstance(env_kwargs, dict):
            raise S.SpecError('env_kwargs must be a JSON object')
        self.sim = Sim(env_id=prm.env, model_path=prm.model, env_kwargs=env_kwargs,
                       control_period=prm.control_period, max_episode_steps=prm.max_episode_steps)
        SIM_BRIDGE_PARAMS.declare(self, names=['joints'], defaults={'joints': list(self.sim.action_map.joints)})
        self.params = prm = SIM_BRIDGE_PARAMS.read(self)  # kept current by on_parameters_set
        self.bridge = Bridge(self.sim, seed=prm.seed, command_joints=prm.joints,
                             max_effort_factor=prm.max_effort_factor)
        self.stepper = Stepper(self.bridge, prm, self, 'effort_controller/commands')
        self.period = self.stepper.period
        SIM_BRIDGE_PARAMS.bind(self)  # the timeouts are live; everything else is read-only
        self.add_post_set_parameters_callback(self.on_parameters_set)

        # publishers / subscriptions / services. env_spec first: discovery announces a node's endpoints in
        # creation order, so a policy that hears our states already knows an env_spec is coming (it waits for
        # it rather than command in its own joint order)
        self.pub_spec = self.create_publisher(String, 'env_spec', LATCHED_QOS)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.pub_odom = self.create_publisher(Odometry, 'odom', STATE_QOS) if self.sim.has_base else None
        self.pub_clock = self.create_publisher(Clock, prm.clock_topic, STATE_QOS) if prm.publish_clock else None
        # positions of the observation's simulator-only elements in the env's observation vector
        self.extra_index = S.ObservationBuilder(self.sim.observation_spec).extra_index
        self.pub_extras = (self.create_publisher(Float64MultiArray, 'observation_extras', STATE_QOS)
                           if prm.publish_extras and len(self.extra_index) else None)
        self.pub_transitions = self.create_publisher(
            Float64MultiArray, 'transitions',
            QoSProfile(depth=prm.transitions_depth, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_episodes = self.create_publisher(String, 'episodes', QoSProfile(depth=100))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', QoSProfile(depth=10))
        self.sub_cmd = self.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                                self.on_command, COMMAND_QOS, callback_group=TakenByTheNode())
        self.stepper.command_topic = self.sub_cmd.topic_name
        self.commands = GidTaker(self.sub_cmd)
        self.gate = CommanderGate(prm.commander)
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
        self.msg_odom.header.frame_id = prm.odom_frame
        self.msg_odom.child_frame_id = prm.base_frame
        self.msg_clock = Clock()
        self.msg_extras = transition_msg.make_extras_msg(len(self.extra_index))
        obs_dim = int(self.sim.observation_spec['dim'])
        self.msg_transition = transition_msg.make_transition_msg(obs_dim, self.sim.nu)
        # this process's id on the transition stream: consumers tell a restart from old data by it
        self.session = transition_msg.new_session()

        self._publish_spec(env_kwargs)
        if self.mode == 'lockstep':
            wall_timer(self, prm.republish_period, self.stepper.on_republish_tick)
        else:
            wall_timer(self, self.period, self.on_realtime_tick)
        wall_timer(self, prm.diagnostics_period, self.publish_diagnostics)
        wall_timer(self, self.GRAPH_PERIOD_S, self.look_at_graph)
        self.get_logger().info(
            f'{self.sim.name}: {self.mode}, dt={self.sim.dt:g}s, period={self.period:g}s, '
            f'joints={self.sim.joint_names}, commands={self.bridge.command_joints}, seed={self.bridge.seed}, '
            f'session={self.session}'
            + (', paused' if self.stepper.paused else ''))
        if self.stepper.wait_for_consumers > 0:
            self.get_logger().info(f'waiting for {self.stepper.wait_for_consumers} transitions consumer(s) before '
                                   'the first state (wait_for_consumers)')
            self.wait_timer = wall_timer(self, 0.05, self.on_wait_tick)
        elif not self.stepper.paused:
            self.stepper.start()

    def on_wait_tick(self):
        if self.stepper.on_wait_tick():
            self.wait_timer.cancel()

    def on_parameters_set(self, params):
        """An accepted change (the live timeouts): the typed parameters, and the stepper's, follow it."""
        self.params = self.stepper.params = SIM_BRIDGE_PARAMS.updated(self.params, params)

    # ------------------------------------------------------------------------------------ Outputs (stepping)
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
        # no reader matched (volatile QoS): nobody could receive it, so skip the serialisation
        if not republish and self.pub_clock is not None and self.pub_clock.get_subscription_count():
            self.msg_clock.clock.sec, self.msg_clock.clock.nanosec = sec, nsec
            self.pub_clock.publish(self.msg_clock)

    def publish_transition(self, tr):
        if not self.pub_transitions.get_subscription_count():
            return
        transition_msg.pack_into(self.msg_transition, tr['obs'], tr['action'], tr['reward'], tr['next_obs'],
                                 tr['terminated'], tr['truncated'], tr['episode'], tr['step'], tr['index'],
                                 tr['stamp_ns'], self.session)
        self.pub_transitions.publish(self.msg_transition)

    def publish_episode(self, summary):
        self.pub_episodes.publish(String(data=json.dumps(summary)))

    def take_commands(self):
        return [command_of(msg, info) for msg, info in self._drain()]

    def log(self, level, line):
        # two call sites: rclpy's logger refuses one site logging at two severities
        if level == 'warn':
            self.get_logger().warn(line)
        else:
            self.get_logger().info(line)

    def command_publishers(self):
        return self.sub_cmd.get_publisher_count()

    def ack_publishers(self):
        return self.sub_ack.get_publisher_count()

    def transition_readers(self):
        return self.pub_transitions.get_subscription_count()

    def commander_name(self):
        return self.gate.node_of(self.gate.commander) if self.gate.commander else ''

    # ------------------------------------------------------------------------------------ inputs
    def on_command(self, msg, info):
        self.bridge.counters['commands_received'] += 1
        if self._from_commander(info):
            self.stepper.on_command(command_of(msg, info))

    def on_ack(self, msg):
        self.stepper.on_ack(msg.key, msg.value)

    def on_realtime_tick(self):
        for got in self._drain():  # the commands since the last tick: the newest is held
            self.on_command(*got)
        self.stepper.on_realtime_tick()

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
            self.log('warn' if line.startswith(('refusing', 'another')) else 'info', line)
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

    # ------------------------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self):
        stepping = self.stepper.timing()
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=f'{self.get_fully_qualified_name()}',
                              hardware_id=self.sim.name, message=f'{self.mode} episode {self.bridge.episode}')
        if self.stepper.paused:
            st.message += ' (paused)'
        vals = dict(self.bridge.counters)
        vals.update(stepping)
        vals.update(commander=self.commander_name(), command_publishers=len(self.gate.publishers),
                    publisher_identity=int(self.commands.identifies))
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        if any(self.bridge.counters[r] for r in ('wrong_length', 'non_finite', 'absurd_magnitude', 'empty',
                                                 'other_commander')) or self.gate.ambiguous(self.commands.identifies):
            st.level = DiagnosticStatus.WARN
        msg = DiagnosticArray(status=[st])
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.bridge.stamp
        self.pub_diag.publish(msg)
        if self.mode == 'realtime' and self.stepper.rt_steps:
            c = self.bridge.counters
            self.get_logger().info(f'realtime factor {self.stepper.rtf:.3f} (overall {self.stepper.rtf_total:.3f}), '
                                   f'overruns {c["period_overruns"]}, dropped {c["steps_dropped"]}',
                                   throttle_duration_sec=10.0)

    # ------------------------------------------------------------------------------------ services
    def on_reset(self, request, response):
        response.success, response.message = True, self.stepper.reset()
        return response

    def on_pause(self, request, response):
        response.success, response.message = True, self.stepper.pause()
        return response

    def on_resume(self, request, response):
        response.success, response.message = True, self.stepper.resume()
        return response


def command_of(msg, info):
    """An effort command message (and its message info) -> the Stepper's Command."""
    dim = msg.layout.dim
    return Command(msg.data, dim[0].label if dim else '', (info.get('source_timestamp') or 0) if info else 0)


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
    except (S.SpecError, ParamError) as e:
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
