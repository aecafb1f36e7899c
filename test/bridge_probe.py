"""Test-side helpers for talking to a real sim_bridge process over real topics (shared by the bridge tests).

`BridgeProcess` starts the `sim_bridge` executable as a subprocess (inheriting the test session's DDS
isolation) and always kills it; `Probe` is an in-test rclpy node that records every message the bridge
publishes and sends commands / calls services.
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from detctl_ros.transition_msg import unpack_extras, unpack_transition

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _ros_value(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, dict):
        return "'" + json.dumps(v) + "'"  # YAML single-quoted: stays a string parameter
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(str(x) for x in v) + ']'
    return str(v)


class BridgeProcess:
    def __init__(self, log_dir, ns='/', **params):
        self.ns = ns.rstrip('/')
        cmd = [sys.executable, '-m', 'detctl_ros.sim_bridge_node', '--ros-args', '-r', f'__ns:={ns}']
        for k, v in params.items():
            cmd += ['-p', f'{k}:={_ros_value(v)}']
        self.log_path = os.path.join(str(log_dir), f'sim_bridge{self.ns.replace("/", "_")}.log')
        self.log = open(self.log_path, 'w')
        env = dict(os.environ)
        env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=REPO,
                                     start_new_session=True)

    def alive(self):
        return self.proc.poll() is None

    def output(self):
        self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.log.close()


class Probe:
    """Records what one bridge (namespace) publishes; sends commands; calls its services."""

    def __init__(self, node, executor, ns='', clock_topic='/clock', state_depth=10):
        self.node, self.executor, self.ns = node, executor, ns.rstrip('/')
        n = self.ns
        self.states, self.transitions, self.episodes, self.odoms, self.clocks = [], [], [], [], []
        self.extras = {}  # stamp_ns -> observation_extras values (the first copy)
        self.diag = None
        self.spec = None
        self._subs = [
            node.create_subscription(JointState, f'{n}/joint_states', self._on_state,
                                     QoSProfile(depth=state_depth, reliability=ReliabilityPolicy.RELIABLE)),
            node.create_subscription(Float64MultiArray, f'{n}/transitions', self._on_transition,
                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)),
            node.create_subscription(String, f'{n}/episodes', lambda m: self.episodes.append(json.loads(m.data)),
                                     QoSProfile(depth=100)),
            node.create_subscription(Odometry, f'{n}/odom', self.odoms.append, STATE_QOS),
            node.create_subscription(Clock, clock_topic, self.clocks.append, STATE_QOS),
            node.create_subscription(Float64MultiArray, f'{n}/observation_extras', self._on_extras, STATE_QOS),
            node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, QoSProfile(depth=50)),
            node.create_subscription(String, f'{n}/env_spec', self._on_spec, QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
        ]
        self.pub = node.create_publisher(Float64MultiArray, f'{n}/effort_controller/commands', STATE_QOS)
        self.clients = {s: node.create_client(Trigger, f'{n}/{s}') for s in ('reset', 'pause', 'resume')}
        self.answered = set()

    def _on_state(self, m):
        self.states.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m, time.monotonic()))

    def _on_extras(self, m):
        values, stamp = unpack_extras(m)
        self.extras.setdefault(stamp, values.copy())

    def _on_transition(self, m):
        self.transitions.append(unpack_transition(m))

    def _on_diag(self, m):
        for st in m.status:
            if st.name == f'{self.ns}/sim_bridge':
                self.diag = {kv.key: kv.value for kv in st.values}

    def _on_spec(self, m):
        self.spec = json.loads(m.data)

    def destroy(self):
        for s in self._subs:
            self.node.destroy_subscription(s)
        self.node.destroy_publisher(self.pub)
        for c in self.clients.values():
            self.node.destroy_client(c)

    # -------------------------------------------------------------------------------- waiting
    def spin_until(self, pred, timeout=10.0, what='condition'):
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout}s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.002)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.002)

    def wait_connected(self, timeout=20.0):
        self.spin_until(lambda: self.states and self.pub.get_subscription_count() > 0 and self.spec,
                        timeout, 'the bridge to publish a state and match the command topic')

    def counter(self, key, fresh=True, timeout=5.0):
        """A /diagnostics counter; fresh=True waits for a diagnostics message newer than the call."""
        if fresh:
            self.diag = None
        self.spin_until(lambda: self.diag is not None, timeout, 'diagnostics')
        return float(self.diag[key])

    # -------------------------------------------------------------------------------- acting
    def send(self, efforts, label=None):
        m = Float64MultiArray()
        if label is not None:  # e.g. a policy_node resend: 'answers_stamp_ns:<stamp>'
            m.layout.dim = [MultiArrayDimension(label=label, size=len(efforts), stride=len(efforts))]
        m.data = [float(v) for v in efforts]
        self.pub.publish(m)

    def latest(self):
        return self.states[-1]

    def wait_unanswered(self, timeout=5.0):
        """Newest state whose stamp we have not answered (lockstep handshake: one answer per stamp)."""
        self.spin_until(lambda: self.states and self.states[-1][0] not in self.answered, timeout,
                        'a new state stamp')
        return self.states[-1]

    def transition_for(self, stamp, timeout=5.0):
        self.spin_until(lambda: any(t['stamp_ns'] == stamp for t in self.transitions[-3:]), timeout,
                        f'transition with stamp {stamp}')
        return next(t for t in reversed(self.transitions) if t['stamp_ns'] == stamp)

    def wait_stamps(self, stamps, odom=False, timeout=5.0):
        """Wait until joint_states (and odom) with each of these stamps arrived: topics are delivered
        independently, so a transition can be seen before the state with the same stamp."""
        want = set(stamps)

        def have():
            got = {s for s, _, _ in self.states}
            if odom:
                got &= {o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in self.odoms}
            return want <= got
        self.spin_until(have, timeout, f'states with stamps {sorted(want)[:3]}...')

    def answer(self, stamp, efforts):
        self.answered.add(stamp)
        self.send(efforts)

    def run_lockstep(self, efforts_list, zero):
        """Answer states one by one with efforts_list (terminal states are answered with `zero`, which
        the bridge consumes without stepping). Returns [(state_msg_answered, efforts)] in order."""
        done_prev = True  # the first state is an episode start: no transition belongs to it
        log = []
        k = 0
        while k < len(efforts_list):
            stamp, msg, _ = self.wait_unanswered()
            if not done_prev:
                tr = self.transition_for(stamp)
                if tr['terminated'] or tr['truncated']:
                    self.answer(stamp, zero)
                    done_prev = True
                    log.append(('terminal', stamp, msg))
                    continue
            done_prev = False
            self.answer(stamp, efforts_list[k])
            log.append(('step', stamp, msg))
            k += 1
        return log

    def call(self, service, timeout=5.0):
        cli = self.clients[service]
        self.spin_until(lambda: cli.service_is_ready(), timeout, f'service {service}')
        fut = cli.call_async(Trigger.Request())
        self.spin_until(fut.done, timeout, f'{service} response')
        return fut.result()


def joint_arrays(msg):
    return list(msg.name), np.array(msg.position), np.array(msg.velocity), np.array(msg.effort)


def odom_dict(o):
    p, q = o.pose.pose.position, o.pose.pose.orientation
    tl, ta = o.twist.twist.linear, o.twist.twist.angular
    return {'position': [p.x, p.y, p.z], 'orientation': [q.w, q.x, q.y, q.z],
            'linear': [tl.x, tl.y, tl.z], 'angular': [ta.x, ta.y, ta.z]}


def make_ros(name='bridge_probe'):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return ctx, node, ex


def close_ros(ctx, node, ex):
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
