"""Shared pieces of the trainer/bag topic-level tests: node executables as subprocesses, an rclpy probe.

Nothing is mocked: sim_bridge, policy_node, trainer_node and `detctl record` run as the real executables
on the test session's DDS domain (conftest.py), and the probe is a real rclpy node reading /diagnostics.
"""
import os
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from node_process import BIN, NodeProcess, ros_params, wait_until

ENV_ID = 'InvertedPendulum-v5'
# The reference setting that solves InvertedPendulum offline in ~7.5k steps (hidden 64-64, lr 1e-3, batch 128).
SMALL = ['hidden=[64,64]', 'batch_size=128', 'actor_lr=0.001', 'critic_lr=0.001', 'learning_starts=1000']


class Proc(NodeProcess):
    """An executable as a subprocess, its output in a log file the test can read."""

    def __init__(self, exe, args=(), params=None, ns=None, log_dir='/tmp', name=None, prefix=()):
        cmd = [os.path.join(BIN, exe), *args]
        if params is not None or ns:
            cmd += ['--ros-args'] + (['-r', '__ns:=%s' % ns] if ns else []) + ros_params(params)
        super().__init__(cmd, log_dir, name or exe, prefix)


def bridge(log_dir, ns=None, seed=0, prefix=(), **extra):
    params = {'env': ENV_ID, 'seed': seed, 'mode': 'lockstep', **extra}
    if ns:
        params['clock_topic'] = 'clock'  # several bridges: one clock each, in its namespace
    return Proc('sim_bridge', params=params, ns=ns, log_dir=log_dir, name='bridge' + (ns or '').replace('/', '-'),
                prefix=prefix)


def explorer(log_dir, checkpoint, ns=None, seed=0, sigma=0.5, sigma_end=0.1, anneal=8000, prefix=()):
    return Proc('policy_node', params={
        'checkpoint': checkpoint, 'mode': 'explore', 'explore_sigma': sigma, 'explore_sigma_end': sigma_end,
        'explore_anneal_steps': anneal, 'explore_seed': seed, 'follow_topic': '/trainer/new_policy',
        'watchdog_timeout': 0.0}, ns=ns, log_dir=log_dir, name='explorer' + (ns or '').replace('/', '-'),
        prefix=prefix)


def trainer(log_dir, run_dir, sources=('',), algo='td3', sets=(), prefix=(), **params):
    p = {'env': ENV_ID, 'algo': algo, 'run_dir': run_dir, 'sources': list(sources), 'set': list(sets) or [''],
         'diagnostics_period': 0.5}
    p.update(params)
    return Proc('trainer_node', params=p, log_dir=log_dir, name='trainer', prefix=prefix)


def wait_file(path, timeout=60.0, proc=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if os.path.exists(path):
            return True
        if proc is not None and not proc.alive():
            raise AssertionError('%s exited (%s) before writing %s:\n%s' % (proc.name, proc.p.returncode, path,
                                                                            proc.text()[-3000:]))
        time.sleep(0.1)
    return False


class Probe:
    """The test's rclpy node: the newest /diagnostics values of every status, by status name."""

    def __init__(self, name='trainer_probe'):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.diag = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_diag(self, msg):
        for st in msg.status:
            d = {kv.key: kv.value for kv in st.values}
            d['_message'] = st.message
            d['_t'] = time.monotonic()
            self.diag[st.name] = d

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, pred, timeout, procs=()):
        return wait_until(pred, timeout, procs, idle=lambda: self.executor.spin_once(timeout_sec=0.05))

    def value(self, status, key, cast=float, default=None):
        d = self.diag.get(status)
        if d is None or key not in d:
            return default
        return cast(d[key])

    def fresh(self, status, seconds=1.5):
        """Values of `status` published within the last `seconds` (or None)."""
        d = self.diag.get(status)
        return d if d is not None and time.monotonic() - d['_t'] < seconds else None

    def dump(self):
        """Every status's newest values, one per line (an assertion message pytest does not truncate)."""
        now = time.monotonic()
        return '\n' + '\n'.join('%s (%.1f s ago): %s' % (name, now - d['_t'], {k: v for k, v in d.items() if k != '_t'})
                                for name, d in sorted(self.diag.items()))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def trainer_status(source=None):
    return '/trainer: trainer' if source is None else '/trainer: source %s' % (source or '/')


def bridge_status(ns=None):
    return '%s/sim_bridge' % (ns or '')
