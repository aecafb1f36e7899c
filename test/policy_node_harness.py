"""Shared pieces of the policy_node topic-level tests: real executables as subprocesses, a real rclpy probe.

Nothing here mocks ROS: the probe is an rclpy node on the test session's DDS domain (conftest.py), it
talks to `policy_node` / `sim_bridge` processes over loopback topics and the standard lifecycle and
parameter services.
"""
import hashlib
import os
import subprocess
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from node_process import BIN, NodeProcess, ros_params

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
LATCHED = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SEC = 1_000_000_000


def train_checkpoint(env_id, run_dir, steps=300, extra=(), algo='td3'):
    """A real (briefly trained) checkpoint through the public CLI (TD3 400-300 unless `algo` says otherwise);
    returns its directory."""
    final = os.path.join(run_dir, 'final')
    if not os.path.isdir(final):
        cmd = [os.path.join(BIN, 'detctl'), 'train', '--algo', algo, '--env', env_id, '--run-dir', run_dir,
               '--no-progress', '--set', 'total_steps=%d' % steps, '--set', 'learning_starts=%d' % (steps // 2),
               '--set', 'eval_every=1000000', '--set', 'eval_episodes=1', '--set', 'tensorboard=false',
               '--set', 'save_replay=false', *extra]
        subprocess.run(cmd, check=True, capture_output=True, timeout=300, env=dict(os.environ))
    return final


def ckpt_for(tmp_path_factory, env_id, seed=0, extra=(), algo='td3'):
    """One training per checkpoint and pytest session (the directory is reused across tests and modules)."""
    tag = hashlib.sha256(repr(tuple(extra)).encode()).hexdigest()[:8] if extra else '0'
    run = tmp_path_factory.getbasetemp() / ('ckpt-%s-%s-s%d-%s' % (algo, env_id, seed, tag))
    return train_checkpoint(env_id, str(run), extra=('--seed', str(seed), *extra), algo=algo)


class Proc(NodeProcess):
    """A node executable as a subprocess; its log goes to a file the test can read."""

    def __init__(self, exe, params=None, log_dir='/tmp', name=None, ros_args=()):
        super().__init__([os.path.join(BIN, exe), '--ros-args', *ros_args, *ros_params(params)], log_dir,
                         name or exe)


class Probe:
    """The test's own rclpy node: publishes states, records commands/diagnostics, calls services."""

    def __init__(self, name='probe', node='/policy_node', ns=''):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.target = node
        self.commands = []   # (monotonic time, np.ndarray)
        self.command_labels = []  # each command's layout.dim labels (a lockstep resend names its stamp)
        self.diag = {}       # latest DiagnosticStatus values of `node`, as a dict
        n = self.node
        n.create_subscription(Float64MultiArray, ns + 'effort_controller/commands', self._on_cmd, QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.js_pub = n.create_publisher(JointState, ns + 'joint_states', QOS)
        self.odom_pub = n.create_publisher(Odometry, ns + 'odom', QOS)
        self.change = n.create_client(ChangeState, node + '/change_state')
        self.get = n.create_client(GetState, node + '/get_state')
        self.set_params = n.create_client(SetParameters, node + '/set_parameters')
        self.reload = n.create_client(Trigger, node + '/reload')

    def _on_cmd(self, msg):
        self.commands.append((time.monotonic(), np.array(msg.data, dtype=np.float64)))
        self.command_labels.append([d.label for d in msg.layout.dim])

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.startswith(self.target + ':'):
                self.diag = {kv.key: kv.value for kv in st.values}
                self.diag['_level'] = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else st.level
                self.diag['_message'] = st.message

    def spin_until(self, pred, timeout=10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return pred()

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for_node(self, timeout=30.0):
        """Until the policy node's lifecycle services answer and it subscribes to our joint_states."""
        assert self.get.wait_for_service(timeout_sec=timeout), 'policy node services never appeared'
        assert self.spin_until(lambda: self.js_pub.get_subscription_count() > 0, timeout)
        self.state()  # answered: the service has matched our response reader too (see state())

    def state(self):
        # Read-only, so a lost answer is asked again: Fast DDS drops a service response ("failed to send
        # response (timeout)") when the service has not yet discovered the client's response reader,
        # although wait_for_service already returned true on the client side.
        return self.call(self.get, GetState.Request(), timeout=3.0, attempts=4).current_state.label

    def transition(self, transition_id):
        req = ChangeState.Request()
        req.transition.id = transition_id
        return self.call(self.change, req).success

    def set_param(self, name, value):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        res = self.call(self.set_params, SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
        return res.results[0]

    def call(self, client, req, timeout=10.0, attempts=1):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        for _ in range(attempts):
            fut = client.call_async(req)
            if self.spin_until(fut.done, timeout):
                return fut.result()
            client.remove_pending_request(fut)
        raise AssertionError('no answer from %s (%d attempts)' % (client.srv_name, attempts))

    def send_state(self, stamp_ns, names, position, velocity, wait=True, timeout=3.0):
        """Publish one JointState; with wait, return the next command (or None if none came)."""
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), SEC)
        m.name = list(names)
        m.position = [float(x) for x in position]
        m.velocity = [float(x) for x in velocity]
        self.spin_for(0.05)  # take in commands already on the way (e.g. a watchdog zero) before counting
        k = len(self.commands)
        self.js_pub.publish(m)
        if not wait:
            return None
        self.spin_until(lambda: len(self.commands) > k, timeout)
        return self.commands[k][1] if len(self.commands) > k else None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def announce_publisher(probe, topic):
    return probe.node.create_publisher(String, topic, LATCHED)
