"""policy_node: serve a trained DDPG/TD3 actor on ROS 2 topics, deterministically and safely.

    ros2 run detctl_ros policy_node --ros-args -p checkpoint:=runs/.../final

joint_states (+ odom for floating-base models) in, effort_controller/commands out, one command per state
stamp. A managed (lifecycle) node: configure = load + validate, activate = serve, deactivate = zero effort,
cleanup = unload; `autostart` (default true) walks configure -> activate at start. All decisions are in
detctl_ros.policy_logic (pure); this file converts messages at the edge and wires ROS entities.
"""
import array
import json
import os
import queue
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import SetBool, Trigger

from detctl_ros import package_uri, safety
from detctl_ros.params import ParamError
from detctl_ros.policy_node_params import POLICY_NODE_PARAMS
from detctl_ros.policy_logic import (REJECT_REASONS, EffortMapper, ExplorationNoise, LatencyStats, PolicyCore,
                                     RateMatch, RateMeter, RejectCounters, Served, Watchdog, bridge_spec_problems,
                                     checkpoint_problems)
from detctl_ros.spin import init_with_stop_flag, make_executor, spin, wall_timer
from detctl_ros.transition_msg import TransitionError, unpack_extras
from sim_bridge.bridge import ANSWERS_LABEL, STOP_LABEL

# Reliable keep-last, as ros2_control's joint_state_broadcaster / forward controllers (docs/topics.md).
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                       durability=DurabilityPolicy.VOLATILE)
# How long states wait for a matched env_spec's data before being served in the configured order (s).
SPEC_WAIT_S = 5.0
# Announcements are latched so an explorer started after the trainer still gets the newest actor.
ANNOUNCE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# sim_bridge's `episodes` summaries (keep-last 100 there); only their arrival matters here.
EPISODES_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                          durability=DurabilityPolicy.VOLATILE)
# Read at configure: refused while configured (cleanup and configure again to change them).
READ_AT_CONFIGURE = ('backend', 'mode', 'command_joints', 'follow_topic', 'watchdog_period', 'observation_extras',
                     'diagnostics_period')


def checkpoint_id(path, manifest):
    """Short identity of what is served: directory name, step count and weights hash prefix."""
    return '%s@%s:%s' % (os.path.basename(os.path.normpath(path)), manifest.get('env_steps'),
                         str(manifest.get('weights_sha256', ''))[:12])


def resolve_checkpoint(path):
    """A checkpoint parameter or announcement -> its directory (package://<pkg>/<path> through the ament index)."""
    from policies.checkpoint import CheckpointError
    try:
        return package_uri.resolve(path)
    except ValueError as e:
        raise CheckpointError(str(e)) from None


def load_served(path, backend='torch', command_joints=None, seen_joints=None, explore=None, probe_obs=None,
                allow_extras=False):
    """Load + validate a checkpoint; raises with a clear reason. Runs in the loader thread."""
    from policies.checkpoint import CheckpointError, load_manifest
    path = resolve_checkpoint(path)
    manifest = load_manifest(path)  # cheap checks first: a bad manifest fails before any weights are read
    probs = checkpoint_problems(manifest, command_joints, seen_joints, allow_extras)
    if probs:
        raise CheckpointError('%s cannot drive these joints: %s' % (path, '; '.join(probs)))
    if backend == 'onnx':
        from policies.export import load_onnx_actor
        actor = load_onnx_actor(path)
    else:
        from policies.actor import load_actor
        actor = load_actor(path)
    served = Served(actor, checkpoint_id(path, actor.manifest), command_joints, explore)
    probe = probe_obs if probe_obs is not None else np.zeros(served.obs.dim)
    a = np.asarray(actor.act(probe), dtype=np.float64)  # a forward pass before it may serve
    if a.shape != served.efforts.zero.shape or not np.isfinite(a).all():
        raise CheckpointError('%s: actor output %s on a probe observation is not %d finite values'
                              % (path, a, served.efforts.zero.size))
    served.reset_memory()   # the probe is not a command
    served.path = path
    return served


class PolicyNode(LifecycleNode):

    def __init__(self, **node_kwargs):
        super().__init__('policy_node', **node_kwargs)
        POLICY_NODE_PARAMS.declare(self)
        self.params = POLICY_NODE_PARAMS.read(self)  # kept current by on_parameters_set

        self.counters = RejectCounters(self.params.log_throttle)
        self.latency = LatencyStats()
        self.input_rate = RateMeter(time.monotonic())
        self.command_rate = RateMeter(time.monotonic())
        self.watchdog = Watchdog(self.params.watchdog_timeout)
        self.core = None            # PolicyCore while configured
        self.active = False
        self.ready = None           # a validated Served from the loader thread, swapped in by the next state
        self.watchdog_trips = 0
        self.reloads, self.reload_failures, self.last_reload = 0, 0, 'none'
        self.seen_joints = None
        self.last_obs = None
        self.explore = None
        self.awaiting_checkpoint = False  # configured in explore mode without a checkpoint (see on_configure)
        self._loads = queue.Queue()
        self._loader = threading.Thread(target=self._loader_loop, name='checkpoint-loader', daemon=True)
        self._loader.start()
        self._cmd = Float64MultiArray()
        self._resend_cmd = Float64MultiArray()
        self._stop_cmd = Float64MultiArray()
        self.resend_after = float(self.params.lockstep_resend)
        self.answer_t = 0.0         # monotonic time the newest stamp was answered (or last resent)
        self.resends = 0            # lockstep answers sent again (the first copy never reached the bridge)
        self.unmatched = 0          # states left unanswered: nobody subscribed to our commands yet
        self.matched = False        # a command subscriber was seen (asked again after a sim restart only)
        self.supervisor = None      # safety.Supervisor while configured
        self.rate = None            # RateMatch while configured (realtime only)
        self.estopped = False       # latched e-stop: no activation until cleared
        self.estops = 0
        self.stop_cause = None      # why the next deactivation happens (guard, estop; else 'deactivate')
        self.env_facts = {}         # (env id, kwargs) -> (control period, joint limits) of a trained-on env
        self.said_slow = False

        self.pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands', STATE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # a simulator's episode summaries: an actor that reads its last actions starts each episode from none
        self.sub_episodes = self.create_subscription(String, 'episodes', self.on_episode, EPISODES_QOS)
        self.sub_joints = self.create_subscription(JointState, 'joint_states', self.on_joint_state, STATE_QOS)
        self.sub_odom = self.create_subscription(Odometry, 'odom', self.on_odom, STATE_QOS)
        self.sub_extras = self.create_subscription(Float64MultiArray, 'observation_extras', self.on_extras,
                                                   STATE_QOS)
        self.extras_seen = 0        # observation_extras messages taken (a sim that never sends them: logged)
        self.pending_since = None   # monotonic time since when states wait for odom / extras, none answered
        self.sim_command_joints = None  # the order a sim_bridge announced on env_spec (adopted if ours is unset)
        self.sim_spec = None
        self.sub_spec = None
        self.spec_wait = None       # monotonic time states began waiting for a matched env_spec's data
        self.unspecified = 0        # states left unanswered while that env_spec was on its way
        if self.params.env_spec_topic:
            self.sub_spec = self.create_subscription(String, self.params.env_spec_topic,
                                                     self.on_env_spec, ANNOUNCE_QOS)
        follow = self.params.follow_topic
        if follow:
            self.create_subscription(String, follow, self.on_announcement, ANNOUNCE_QOS)
        self.create_service(Trigger, '~/reload', self.on_reload)
        # e-stop: latched on the first true; false (or the service with false) clears it, then activate again
        self.create_subscription(Bool, '~/estop', self.on_estop_msg, STATE_QOS)
        self.create_service(SetBool, '~/set_estop', self.on_estop_service)
        wall_timer(self, self.params.watchdog_period, self.on_watchdog)
        wall_timer(self, self.params.diagnostics_period, self.publish_diagnostics)
        POLICY_NODE_PARAMS.bind(self, self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)

    # ------------------------------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        path = self.params.checkpoint
        mode = self.params.mode  # its choices, and soft_start's, are the table's (detctl_ros.params)
        follow = self.params.follow_topic
        if not path and mode == 'explore' and follow:
            # a collector started before its trainer: serve the first announced checkpoint
            self.awaiting_checkpoint = True
            self.get_logger().info('explore mode without a checkpoint: waiting for the first one announced on '
                                   '%s (no commands until then)' % follow)
            return TransitionCallbackReturn.SUCCESS
        if not path:
            self.get_logger().error('no checkpoint: run with --ros-args -p checkpoint:=<dir> (or, in explore '
                                    'mode, -p follow_topic:=<trainer announcements>)')
            return TransitionCallbackReturn.FAILURE
        try:
            self.explore = self._make_explore(path)
            served = load_served(path, self.params.backend, self._command_joints(),
                                 None, self.explore, allow_extras=self._allow_extras())
            self.core = PolicyCore(served, self.params.on_bad_input, self.params.max_state_age,
                                   self.params.odom_max_skew)
            self.supervisor = self._make_supervisor(served)
        except Exception as e:  # noqa: BLE001 - any load failure is reported, never a crash
            self.core = self.supervisor = None
            self.get_logger().error('configure failed: %s' % e)
            return TransitionCallbackReturn.FAILURE
        self._check_sim_spec()
        if served.obs.needs_extras:
            self.get_logger().warning(
                'this actor needs %d observation elements only a simulator publishes (%s, on %s): it cannot '
                'drive a robot without them' % (len(served.obs.extra_index), served.obs.spec['elements'][
                    served.obs.extra_index[0]].get('name'), self.sub_extras.topic_name))
        self.get_logger().info('serving %s (%s, %s) -> %s' % (served.checkpoint_id, served.manifest.get('env_id'),
                               self.params.mode, self.core.served.efforts.command_joints))
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        if self.estopped:
            self.get_logger().error('activate refused: the e-stop is engaged (clear it with false on %s or %s)'
                                    % (self.estop_topic(), self.get_fully_qualified_name() + '/set_estop'))
            return TransitionCallbackReturn.FAILURE
        if self.core is not None:
            self.core.reset_inputs()
        if self.rate is not None:
            self.rate.reset()
        if self.supervisor is not None:
            self.supervisor.activate(self._soft_start_wanted())
        self.watchdog.reset()
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.active = False
        cause, self.stop_cause = self.stop_cause or 'deactivate', None
        sup = self.supervisor
        if sup is None or sup.begin_stop(cause, time.monotonic()) is not None:
            self.publish_zero('deactivated' if cause == 'deactivate' else cause)
        self._log_supervisor()
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self.core, self.ready, self.explore, self.awaiting_checkpoint = None, None, None, False
        self.supervisor = self.rate = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self.active:
            self.active = False
            if self.supervisor is not None:
                self.supervisor.begin_stop('shutdown', time.monotonic())
            self.publish_zero('shutdown')
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------------------------------------------ safety
    def _trained_facts(self, manifest):
        """(control period s or None, joint limits or None) the actor was trained with: the manifest's, else
        those of the env it names (made once per env; its joint limits only with guard_from_env)."""
        period, limits = manifest.get('control_period'), manifest.get('joint_limits')
        from_env = limits is None and self.params.guard_from_env
        if (period is None or from_env) and manifest.get('env_id'):
            key = (manifest['env_id'], json.dumps(manifest.get('env_kwargs') or {}, sort_keys=True))
            if key not in self.env_facts:
                try:
                    self.env_facts[key] = safety.env_facts(manifest['env_id'], manifest.get('env_kwargs'))
                except Exception as e:  # noqa: BLE001 - a robot without the sim's assets: parameters only
                    self.get_logger().warning('cannot read the control period and joint ranges of %s (%s): set '
                                              'control_period and guard_joints/guard_lower/guard_upper'
                                              % (manifest['env_id'], e))
                    self.env_facts[key] = (None, {})
            dt, lim = self.env_facts[key]
            period = dt if period is None else period
            limits = lim if from_env else limits
        return period, dict(limits or {})

    def _make_supervisor(self, served, keep=None):
        """The supervisor for this actor's command joints from the parameters (raises on bad ones). keep: an
        older supervisor whose state carries over (the command order changed under it)."""
        prm = self.params
        joints = served.efforts.command_joints
        n = len(joints)
        limits = safety.per_joint(prm.effort_limits, n, 'effort_limits')
        if limits is not None:
            limits = np.where(limits > 0, limits, np.inf)  # 0: the action spec's range alone
        lo, hi = safety.effort_bounds(served.manifest['action_spec'], joints, limits)
        period, ranges = self._trained_facts(served.manifest)
        guard = None
        if prm.guard_margin >= 0:
            named = [x for x in prm.guard_joints if x]
            if named:
                lower, upper = list(prm.guard_lower), list(prm.guard_upper)
                if not len(lower) == len(upper) == len(named):
                    raise ValueError('guard_joints (%d), guard_lower (%d) and guard_upper (%d) differ in length'
                                     % (len(named), len(lower), len(upper)))
                ranges = {j: [a, b] for j, a, b in zip(named, lower, upper)}
            guard = safety.JointGuard(ranges, prm.guard_margin) if ranges else None
        sup = safety.Supervisor(joints, lo, hi, safety.per_joint(prm.slew_rate, n, 'slew_rate'), prm.ramp_s,
                                prm.stop_behaviour, safety.per_joint(prm.damping_kd, n, 'damping_kd'),
                                prm.damping_s, guard)
        if keep is not None:
            sup.adopt(keep)
        cp = prm.control_period
        period = period if cp == 0 else (cp if cp > 0 else None)
        if self.rate is None or period is None or self.rate.period_ns != int(round(period * 1e9)):
            self.rate = RateMatch(period) if period else None
        return sup

    def _soft_start_wanted(self):
        how = self.params.soft_start
        return how == 'always' or (how == 'realtime' and not self._lockstep())

    def _lockstep(self):
        return (self.sim_spec or {}).get('mode') == 'lockstep'

    def _log_supervisor(self):
        sup = self.supervisor
        if sup is None or not sup.events:
            return
        for kind, line in sup.events:
            if kind == 'guard':
                self.get_logger().error(line)
            elif kind == 'ramp':
                self.get_logger().info(line)
            else:
                self.get_logger().warning(line)
        sup.events.clear()

    def _stop_answer(self, stamp_ns, names, velocity):
        """While the supervisor damps after a stop: this state's damping effort, or the final zero."""
        sup = self.supervisor
        effort = sup.stop_command(stamp_ns * 1e-9, time.monotonic(), names if len(velocity) == len(names) else None,
                                  velocity)
        if sup.state == 'stopped':
            self.publish_zero('%s, after damping' % sup.cause)
        else:
            self._publish(effort)
        self._log_supervisor()

    def _trip(self, cause, state):
        """A latched stop from inside the serving path (joint guard): deactivate, the stop behaviour answers."""
        self.stop_cause = cause
        self.trigger_deactivate()
        if self.supervisor is not None and self.supervisor.stopping and state is not None:
            self._stop_answer(state[0], state[1], state[3])  # this state is answered by the damping already

    def estop_topic(self):
        return self.get_fully_qualified_name() + '/estop'

    def on_estop_msg(self, msg):
        self._estop(bool(msg.data), 'topic %s' % self.estop_topic())

    def on_estop_service(self, request, response):
        self._estop(bool(request.data), 'service')
        response.success = True
        response.message = ('e-stop engaged: stopped' if self.estopped else
                            'e-stop clear: activate to serve again' if not self.active else 'e-stop clear')
        return response

    def _estop(self, engage, via):
        if engage:
            if not self.estopped:
                self.estops += 1
                self.get_logger().error('E-STOP engaged (%s): stopping; clear it (false) and activate again to '
                                        'serve' % via)
            self.estopped = True
            if self.active:
                self.stop_cause = 'estop'
                self.trigger_deactivate()
        elif self.estopped:
            self.estopped = False
            self.get_logger().warning('e-stop cleared (%s): inactive until activated' % via)

    # ------------------------------------------------------------------------------------ inputs
    def on_joint_state(self, msg):
        t0 = time.perf_counter()
        self.watchdog.feed(time.monotonic())
        self.input_rate.tick()
        self._swap_if_ready()  # hot reload: between two commands, never within one
        core = self.core
        if not self.active or core is None:
            if core is not None and self.supervisor is not None and self.supervisor.stopping:
                st = msg.header.stamp
                stamp_ns = st.sec * 1_000_000_000 + st.nanosec
                if core.gate.classify(stamp_ns) == 'new':  # one command per stamp, damping included
                    core.gate.accept(stamp_ns)
                    self._stop_answer(stamp_ns, msg.name, msg.velocity)
            elif self.active and self.awaiting_checkpoint:
                self._reject('no_checkpoint', 'no checkpoint announced on %s yet'
                             % self.params.follow_topic, 'no')
            return
        if not self.matched and not self._command_subscribed():
            # an answer now would be lost, and its stamp spent: a lockstep bridge would wait for ever (its
            # subscription matches our publisher a little after we see its states); it republishes the state
            self.unmatched += 1
            self.get_logger().info('nobody subscribes to %s yet: state not answered [%d so far]' % (
                self.pub.topic_name, self.unmatched), throttle_duration_sec=5.0)
            return
        if self.sim_spec is None and self._spec_on_its_way():
            return
        st = msg.header.stamp
        stamp_ns = st.sec * 1_000_000_000 + st.nanosec
        if (self.rate is not None and not self._lockstep() and core.gate.classify(stamp_ns) == 'new'
                and not self.rate.admit(stamp_ns)):
            return  # faster than the actor's control period: a later state is answered (counted: decimated)
        now_ns = self.get_clock().now().nanoseconds if core.max_age_ns else None
        self.seen_joints = msg.name
        d = core.on_joint_state(stamp_ns, msg.name, msg.position, msg.velocity, msg.effort, now_ns)
        if d.republished:
            self._resend_if_lost(core)
            return
        self._track_pending(core)
        if d.effort is None and d.reason is None and core.served.obs.needs_extras and not self.extras_seen:
            self.get_logger().warning('waiting for %s: none received yet (a sim_bridge of the same env publishes '
                                      'them unless publish_extras:=false)' % self.sub_extras.topic_name,
                                      throttle_duration_sec=5.0)
        self._act(d, t0)

    def _spec_on_its_way(self):
        # A simulator's env_spec is matched but its (transient local) data not yet here: it can trail the
        # states by seconds under load, and says the command order, which may differ from ours; so no answer
        # until it is in (a lockstep bridge republishes the state). Bounded by SPEC_WAIT_S, then we serve as
        # configured, with a warning. A robot without env_spec is served at once (no matched publisher).
        if self.sub_spec is None or not self.sub_spec.get_publisher_count():
            return False
        now = time.monotonic()
        if self.spec_wait is None:
            self.spec_wait = now
        if now - self.spec_wait > SPEC_WAIT_S:
            self.get_logger().warning('%s has a publisher but no data after %.0f s: serving in the configured '
                                      'command order' % (self.sub_spec.topic_name, SPEC_WAIT_S), once=True)
            return False
        self.unspecified += 1
        self.get_logger().info('%s is on its way: state not answered until it is in [%d so far]' % (
            self.sub_spec.topic_name, self.unspecified), throttle_duration_sec=1.0)
        return True

    def _track_pending(self, core):
        # the time the current run of unanswered, waiting states began (a newer waiting state keeps it)
        if core.pending is None:
            self.pending_since = None
        elif self.pending_since is None:
            self.pending_since = time.monotonic()

    def _command_subscribed(self):
        # asked per state only until a subscriber is there (an rmw call, kept off the steady-state path)
        self.matched = self.pub.get_subscription_count() > 0
        return self.matched

    def _resend_if_lost(self, core):
        now = time.monotonic()
        waited = now - self.answer_t
        if self.resend_after <= 0 or waited < self.resend_after:
            return  # republished while our answer may still be on its way
        got = core.resend()
        if got is None:
            return
        stamp_ns, effort = got
        m = self._resend_cmd
        m.layout.dim = [MultiArrayDimension(label='%s%d' % (ANSWERS_LABEL, stamp_ns), size=effort.size,
                                            stride=effort.size)]
        m.data = array.array('d', effort.tobytes())
        self.pub.publish(m)
        self.answer_t = now
        self.resends += 1
        self.get_logger().warning('lockstep: state %d ns republished %.2f s after our answer: sent it again '
                                  '[%d so far]' % (stamp_ns, waited, self.resends), throttle_duration_sec=1.0)

    def on_episode(self, msg):
        if self.core is None:
            return
        try:
            last = int(json.loads(msg.data)['stamp_ns'])
        except (ValueError, TypeError, KeyError) as e:
            self.get_logger().warning('episodes summary without a readable stamp_ns (%s): the action record '
                                      'is cleared now' % e, throttle_duration_sec=10.0)
            last = None
        self.core.episode_start(last)

    def on_odom(self, msg):
        core = self.core
        if not self.active or core is None or not core.served.obs.needs_odom:
            return
        t0 = time.perf_counter()
        p, q, v, w = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear, msg.twist.twist.angular
        odom = {'position': np.array([p.x, p.y, p.z]), 'orientation': np.array([q.w, q.x, q.y, q.z]),
                'linear': np.array([v.x, v.y, v.z]), 'angular': np.array([w.x, w.y, w.z])}
        st = msg.header.stamp
        d = core.on_odom(st.sec * 1_000_000_000 + st.nanosec, odom)
        self._track_pending(core)
        if d is not None:
            self._act(d, t0)

    def on_extras(self, msg):
        core = self.core
        if not self.active or core is None:
            return
        t0 = time.perf_counter()
        try:
            values, stamp_ns = unpack_extras(msg)
        except TransitionError as e:
            if core.served.obs.needs_extras:
                self._reject('bad_extras', str(e), 'no')
            return
        self.extras_seen += 1
        d = core.on_extras(stamp_ns, values)
        self._track_pending(core)
        if d is not None:
            self._act(d, t0)

    def _act(self, d, t0):
        if d.reason is not None:
            self._reject(d.reason, d.detail)
        if d.effort is None:
            return
        if d.obs is not None:
            self.last_obs = d.obs
        effort = d.effort
        sup = self.supervisor
        if sup is not None and d.state is not None:
            stamp_ns, names, position, velocity = d.state
            if d.reason is not None:
                effort = sup.bad_input(stamp_ns * 1e-9, names if len(velocity) == len(names) else None, velocity,
                                       effort)
            else:
                effort = sup.command(effort, stamp_ns * 1e-9, names, position if len(position) == len(names)
                                     else None)
                if effort is None:  # joint guard
                    self._log_supervisor()
                    self._trip('guard', d.state)
                    return
                self.core.last_effort = effort
            if effort is not d.effort:  # a resend repeats what was sent
                self.core.sent = (stamp_ns, effort)
            if sup.events:
                self._log_supervisor()
        self._publish(effort)
        self.answer_t = time.monotonic()
        self.latency.add(time.perf_counter() - t0)

    def _publish(self, effort, msg=None):
        if msg is None:
            msg = self._cmd
        msg.data = array.array('d', effort.tobytes())
        self.pub.publish(msg)
        self.command_rate.tick()

    def publish_zero(self, why, stop=True):
        """Zero effort; stop=True (deactivate, shutdown, signal) labels it as this policy's last command, so a
        lockstep bridge that already has our answer to its current state notes it instead of refusing it."""
        if self.core is None:
            return
        effort, msg = self.core.zero(), None
        if stop:
            msg = self._stop_cmd
            msg.layout.dim = [MultiArrayDimension(label=STOP_LABEL, size=effort.size, stride=effort.size)]
        self._publish(effort, msg)
        self.get_logger().info('zero effort published (%s)' % why)

    def _reject(self, reason, detail, outcome=None):
        suppressed = self.counters.count(reason, time.monotonic())
        if suppressed is not None:
            more = ' (+%d similar suppressed)' % suppressed if suppressed else ''
            self.get_logger().warning('rejected state [%s]: %s -> %s effort%s' % (
                reason, detail, outcome or self.params.on_bad_input, more))

    def on_watchdog(self):
        self._swap_if_ready()  # same thread as the state callback: still between two commands
        if self.supervisor is not None and self.supervisor.expire(time.monotonic()) is not None:
            self.publish_zero('%s, after damping (no state came)' % self.supervisor.cause)
            self._log_supervisor()
        core = self.core
        if (self.active and core is not None and core.pending is not None and self.pending_since is not None
                and self.watchdog.timeout > 0 and time.monotonic() - self.pending_since > self.watchdog.timeout):
            # states keep waiting for odometry / extras that never come (a robot without them): the newest
            # gets the safe fallback rather than leaving the controller on its last command
            self._act(core.expire_pending(), time.perf_counter())
            self._track_pending(core)
        if self.active and self.watchdog.check(time.monotonic()):
            if (self.sim_spec or {}).get('mode') == 'lockstep':
                return  # a lockstep sim only steps on answers; a zero now would be taken as one (paused sim)
            self.watchdog_trips += 1
            self.get_logger().warning('no joint_states for %.3f s: zero effort until data returns'
                                      % self.watchdog.timeout)
            if self.supervisor is not None:
                self.supervisor.watchdog(self._soft_start_wanted())  # counted; soft start again on return
            self.publish_zero('watchdog', stop=False)

    # ------------------------------------------------------------------------------------ hot reload
    def _allow_extras(self):
        return bool(self.params.observation_extras)

    def _command_joints(self):
        j = [x for x in self.params.command_joints if x] or self.sim_command_joints
        if not j and self.core is not None:
            j = self.core.served.efforts.command_joints
        return j or None

    def _make_explore(self, path):
        if self.params.mode != 'explore':
            return None
        from policies.checkpoint import load_manifest
        spec = load_manifest(resolve_checkpoint(path))['action_spec']
        end = self.params.explore_sigma_end
        sigma = self.params.explore_sigma
        return ExplorationNoise(spec['low'], spec['high'], sigma, end if end >= 0 else sigma,
                                self.params.explore_anneal_steps, self.params.explore_seed,
                                self.params.explore_warmup_steps)

    def request_reload(self, path, why):
        self._loads.put((path, why))

    def _loader_loop(self):
        while True:
            path, why = self._loads.get()
            if path is None:
                return
            while not self._loads.empty():  # only the newest request matters
                path, why = self._loads.get()
                if path is None:
                    return
            try:
                if self.explore is None:  # explore mode started without a checkpoint: the noise is made
                    self.explore = self._make_explore(path)  # from the first one's action box
                served = load_served(path, self.params.backend, self._command_joints(),
                                     self.seen_joints, self.explore, self.last_obs, self._allow_extras())
                probs = bridge_spec_problems(self.sim_spec, served.manifest)[1] if self.sim_spec else []
                if probs:
                    raise ValueError('the simulator cannot be driven by it: ' + '; '.join(probs))
            except Exception as e:  # noqa: BLE001 - a bad checkpoint never replaces the served one
                self.reload_failures += 1
                self.last_reload = 'refused %s: %s' % (path, e)
                self.get_logger().error('hot reload (%s) refused, still serving %s: %s' % (
                    why, self.core.served.checkpoint_id if self.core else 'nothing', e))
                continue
            self.ready = served

    def _swap_if_ready(self):
        # a served node swaps in place; an explorer still waiting for its first checkpoint installs it once active
        if self.ready is not None and (self.core is not None or self.active):
            self._swap(self.ready)

    def _swap(self, served):
        if self.ready is served:  # a newer one the loader may have set meanwhile stays for the next turn
            self.ready = None
        if self.core is None:  # the first checkpoint of an explorer that started without one
            self.core = PolicyCore(served, self.params.on_bad_input, self.params.max_state_age,
                                   self.params.odom_max_skew)
            try:
                self.supervisor = self._make_supervisor(served)
            except ValueError as e:  # parameters that cannot apply to this actor: it is not served
                self.core = None
                self.reload_failures += 1
                self.last_reload = 'refused %s: %s' % (served.path, e)
                self.get_logger().error('cannot serve %s: %s' % (served.checkpoint_id, e))
                return
            self.supervisor.activate(self._soft_start_wanted())
            self.awaiting_checkpoint = False
            self.reloads += 1
            self.last_reload = 'ok %s' % served.checkpoint_id
            self._check_sim_spec()
            self.get_logger().info('serving %s, the first announced checkpoint -> %s' % (
                served.checkpoint_id, served.efforts.command_joints))
            return
        old = self.core.served.checkpoint_id
        try:
            self.core.swap(served)
        except ValueError as e:
            self.reload_failures += 1
            self.last_reload = 'refused %s: %s' % (served.path, e)
            self.get_logger().error('hot reload refused: %s' % e)
            return
        self.reloads += 1
        self.last_reload = 'ok %s' % served.checkpoint_id
        self._check_sim_spec()
        self.get_logger().info('hot reload: %s -> %s' % (old, served.checkpoint_id))

    def on_set_parameters(self, params):
        for p in params:
            if p.name == 'checkpoint' and (self.core is not None or self.awaiting_checkpoint) and p.value:
                from policies.checkpoint import CheckpointError, load_manifest
                try:  # quick manifest checks answer the `ros2 param set` at once; weights load in background
                    probs = checkpoint_problems(load_manifest(resolve_checkpoint(p.value)), self._command_joints(),
                                                self.seen_joints, self._allow_extras())
                except CheckpointError as e:
                    probs = [str(e)]
                if probs:
                    self.reload_failures += 1
                    self.last_reload = 'refused %s: %s' % (p.value, '; '.join(probs))
                    return SetParametersResult(successful=False, reason='; '.join(probs))
                self.request_reload(p.value, 'parameter')
            elif p.name in READ_AT_CONFIGURE and self.core is not None:
                return SetParametersResult(successful=False, reason='%s is read at configure; cleanup and '
                                           'configure again to change it' % p.name)
        return SetParametersResult(successful=True)

    def on_parameters_set(self, params):
        """An accepted change: the typed parameters follow it (the rest are read where they are used)."""
        self.params = POLICY_NODE_PARAMS.updated(self.params, params)
        self.watchdog.timeout = self.params.watchdog_timeout

    def on_reload(self, request, response):
        path = self.params.checkpoint
        if self.core is None and not (self.awaiting_checkpoint and path):
            response.success, response.message = False, 'not configured' if not self.awaiting_checkpoint else \
                'no checkpoint set yet (waiting for an announcement)'
        else:
            self.request_reload(path, 'service')
            response.success = True
            response.message = 'loading %s in the background; the outcome is logged and on /diagnostics' % path
        return response

    def on_announcement(self, msg):
        if (self.core is not None or self.awaiting_checkpoint) and msg.data:
            self.get_logger().info('trainer announced %s' % msg.data)
            self.request_reload(msg.data, 'announcement')

    def on_env_spec(self, msg):
        """A sim_bridge says which command order and gears it applies: adopt its order when ours was not
        set explicitly; any real mismatch blocks the actor (zero effort, logged) rather than drive the
        wrong joints."""
        try:
            doc = json.loads(msg.data)
        except ValueError as e:
            self.get_logger().warning('env_spec is not JSON (%s); not checked' % e)
            return
        old = (self.sim_spec or {}).get('session')
        self.sim_spec = doc
        if old is not None and doc.get('session') != old and self.core is not None:
            # a restarted bridge numbers its stamps from 0 again: they are new states, not out of order
            self.core.reset_inputs()
            self.matched = False  # its command subscription is a new one: wait until it matched us
            self.get_logger().info('the simulator restarted (session %s -> %s): stamps start again'
                                   % (old, doc.get('session')))
        if self.supervisor is not None and self._lockstep() and self.params.soft_start == 'realtime':
            self.supervisor.cancel_ramp()  # a lockstep episode stays exactly detctl eval's
        self._check_sim_spec()

    def _check_sim_spec(self):
        if self.sim_spec is None or self.core is None:
            return
        served = self.core.served
        cj, probs = bridge_spec_problems(self.sim_spec, served.manifest)
        explicit = [x for x in self.params.command_joints if x]
        if cj and not probs and cj != served.efforts.command_joints:
            if explicit:
                probs.append('command_joints parameter %s != simulator order %s' % (explicit, cj))
            else:
                self.sim_command_joints = cj
                served.efforts = EffortMapper(served.manifest['action_spec'], cj)
                if self.supervisor is not None:
                    self.supervisor = self._make_supervisor(served, keep=self.supervisor)
                self.get_logger().info('commanding in the simulator\'s announced order %s' % cj)
        self.core.blocked = '; '.join(probs) or None
        if probs:
            self.get_logger().error('the simulator cannot be driven by %s: %s -> zero effort'
                                    % (served.checkpoint_id, self.core.blocked))

    # ------------------------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self):
        now = time.monotonic()
        st = DiagnosticStatus(name='%s: policy' % self.get_fully_qualified_name(), hardware_id='detctl_ros')
        served = self.core.served if self.core is not None else None
        if served is None and self.awaiting_checkpoint:
            st.level, st.message = DiagnosticStatus.WARN, 'waiting for the first announced checkpoint'
        elif served is None:
            st.level, st.message = DiagnosticStatus.ERROR, 'no checkpoint loaded'
        elif not self.active:
            st.level, st.message = DiagnosticStatus.WARN, 'inactive'
        elif self.watchdog.fired:
            st.level, st.message = DiagnosticStatus.WARN, 'no joint_states (watchdog)'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'serving'
        if self.estopped:
            st.level, st.message = DiagnosticStatus.ERROR, 'e-stop engaged'
        slow = self.rate is not None and not self._lockstep() and self.rate.slow()
        if slow:
            line = ('joint_states at %.1f Hz, slower than the actor\'s trained %.1f Hz' % (
                1.0 / self.rate.input_period_s, 1e9 / self.rate.period_ns))
            if st.level == DiagnosticStatus.OK:
                st.level, st.message = DiagnosticStatus.WARN, line
            if not self.said_slow:
                self.said_slow = True
                self.get_logger().warning(line + ': commands come at the input rate (logged once)')
        vals = {
            'checkpoint': served.checkpoint_id if served else '',
            'checkpoint_path': getattr(served, 'path', '') if served else '',
            'mode': self.params.mode,
            'input_rate_hz': '%.1f' % self.input_rate.rate(now),
            'command_rate_hz': '%.1f' % self.command_rate.rate(now),
            'latency_p50_us': '%.1f' % (self.latency.percentile(50) * 1e6),
            'latency_p99_us': '%.1f' % (self.latency.percentile(99) * 1e6),
            'commands': str(self.core.answered if self.core else 0),
            'republished_ignored': str(self.core.republished if self.core else 0),
            'resends': str(self.resends),
            'unanswered_no_subscriber': str(self.unmatched),
            'unanswered_awaiting_env_spec': str(self.unspecified),
            'observation_extras_taken': str(self.extras_seen),
            'rejected_total': str(self.counters.total),
            'watchdog_trips': str(self.watchdog_trips),
            'reloads': str(self.reloads),
            'reload_failures': str(self.reload_failures),
            'last_reload': self.last_reload,
        }
        if served is not None and served.explore is not None:
            vals['explore_sigma'] = '%.4f' % served.explore.sigma()
        sup = self.supervisor
        vals['estop'] = str(int(self.estopped))
        vals['estops'] = str(self.estops)
        if sup is not None:
            vals['supervisor_state'] = sup.state + (' (%s)' % sup.cause if sup.cause else '')
            vals['stop_behaviour'] = sup.stop
            vals.update({k: str(v) for k, v in sup.counts.items()})
        if self.rate is not None:
            vals['trained_rate_hz'] = '%.1f' % (1e9 / self.rate.period_ns)
            ip = self.rate.input_period_s
            vals['input_stamp_rate_hz'] = '%.1f' % (1.0 / ip) if ip == ip and ip > 0 else 'nan'
            vals['decimated'] = str(self.rate.decimated)
            vals['input_slower_than_trained'] = str(int(slow))
        vals.update({'rejected_' + r: str(self.counters.counts.get(r, 0)) for r in REJECT_REASONS})
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def stop_loader(self):
        self._loads.put((None, None))


def start(node):
    """autostart: configure + activate. False when configure failed (a plain `ros2 run` with a bad
    checkpoint must fail visibly, not idle unconfigured); with autostart:=false the node stays up and
    waits for a configure transition instead."""
    if node.params.autostart:
        if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return False
        node.trigger_activate()
    return True


def abandon(node):
    """After a failed start: stop the loader, destroy the node, shut rclpy down; the exit status (2)."""
    node.stop_loader()
    node.destroy_node()
    rclpy.try_shutdown()
    return 2


def hot_subscriptions(node):
    """What the wait-set loop serves straight off the wait set (detctl_ros.spin), in the order it takes them
    within one pass: an `episodes` summary before a state, since the bridge publishes an episode's summary
    before the next episode's first state, and that state must meet a cleared action record (a loaded
    process often finds both ready in one pass)."""
    return [(node.sub_episodes, node.on_episode), (node.sub_joints, node.on_joint_state), (node.sub_odom, node.on_odom),
            (node.sub_extras, node.on_extras)]


def finish(node, stop):
    """Last words: zero effort (acknowledged by the readers, or 1 s), then the loader thread goes."""
    if node.active:
        node.active = False
        node.publish_zero('signal %s' % (stop[0] if stop else 'exit'))
        node.pub.wait_for_all_acked(rclpy.duration.Duration(seconds=1.0))
    node.stop_loader()


def main(args=None):
    # Our own SIGINT/SIGTERM handling: rclpy's default handler shuts the context down before we could
    # publish the final zero-effort command.
    stop = init_with_stop_flag(args)
    import torch
    torch.set_num_threads(1)  # deterministic, and the control loop must not fight torch's thread pool
    try:
        node = PolicyNode()
    except ParamError as e:  # a value outside its choices or range: one clear line, exit 2
        print('policy_node: error: %s' % e, file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    kind = node.params.executor
    executor = make_executor(kind)
    executor.add_node(node)
    if not start(node):
        return abandon(node)
    try:
        spin(node, executor, kind, hot_subscriptions(node), stop)
    finally:
        finish(node, stop)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
