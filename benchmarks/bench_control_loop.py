"""Control-loop speed: sim_bridge + policy_node in lockstep over real topics, vs sim_bridge + a bare echo node.

Both pairs run in this one invocation, alternating, on the same machine state. Each responder answers every
new joint_states stamp once (the lockstep protocol): policy_node with the Hopper 400-300 TD3 actor, the echo
node with a constant zero effort and nothing else. The numbers come from the bridge's /clock, which it
publishes once per new state: steps/s, and the round trip state(t) -> state(t+1) (p50/p99: publish,
responder, command, physics step, next publish). policy_node's own state-receipt -> command-publish latency
comes from its /diagnostics. CPU per step of each process is read from /proc.

    .venv/bin/python benchmarks/bench_control_loop.py            # Hopper; waitset + composed; 3 x 8 s each
    .venv/bin/python benchmarks/bench_control_loop.py --executors waitset,single,events,multi --seconds 5

Layouts: `waitset`/`single`/`events`/`multi` run sim_bridge and the responder as two processes (the
responder spinning with that executor); `composed` runs them as one process and one thread (sim_policy for
the policy, the same composition for the echo), still over real DDS topics, with CPU reported for the
whole process under "bridge".

Numbers are comparable within one invocation only (this 2-core machine is shared); CPU per step is the
least load-sensitive of them.

Targets: >= 1000 lockstep steps/s with policy_node, and its p99 <= 1.3x the bare echo's.
"""
import argparse
import array
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
BIN = os.path.dirname(sys.executable)

from detctl_ros.ros_env import isolate_dds  # noqa: E402 - importable once sys.path names the checkout


def cpu_seconds(pid):
    """utime + stime of a process from /proc (CPU per step is meaningful even on a loaded machine)."""
    with open('/proc/%d/stat' % pid) as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


# ------------------------------------------------------------------------------------------ echo node
def echo(args):
    """The bare baseline: one subscription, one publisher, answer each new stamp with zeros."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from detctl_ros.policy_node import STATE_QOS
    from detctl_ros.spin import make_executor, spin
    rclpy.init()
    node = rclpy.create_node('bench_echo')
    pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', STATE_QOS)
    cmd = Float64MultiArray()
    cmd.data = array.array('d', [0.0] * args.act_dim)
    last = [None]

    def on_state(msg):
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp != last[0]:  # a republished state is answered once only
            last[0] = stamp
            pub.publish(cmd)

    sub = node.create_subscription(JointState, 'joint_states', on_state, STATE_QOS)
    stop = []
    signal.signal(signal.SIGINT, lambda s, f: stop.append(s))
    signal.signal(signal.SIGTERM, lambda s, f: stop.append(s))
    if args.executor == 'composed':  # the bridge in this process too, as sim_policy composes it with the policy
        from rclpy.parameter import Parameter

        from detctl_ros.sim_bridge_node import SimBridgeNode, spin_lockstep
        bridge = SimBridgeNode(parameter_overrides=[Parameter(k, value=v) for k, v in bridge_params(args).items()])
        executor = make_executor('single', node.context)
        executor.add_node(node)
        executor.add_node(bridge)
        spin_lockstep(bridge, executor, stop, [(sub, on_state)])
        bridge.destroy_node()
    else:
        executor = make_executor(args.executor, node.context)
        executor.add_node(node)
        spin(node, executor, args.executor, [(sub, on_state)], stop)
    node.destroy_node()
    rclpy.try_shutdown()


def bridge_params(args):
    # no early termination, so every run steps continuously (resets would cost differently)
    return {'env': args.env, 'seed': 0, 'mode': 'lockstep', 'max_episode_steps': 100000000,
            'env_kwargs': '{"terminate_when_unhealthy": false}'}


# ------------------------------------------------------------------------------------------ one run
class Monitor:
    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('bench_monitor', context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ticks = array.array('d')
        self.recording = False
        self.diag = {}
        self.node.create_subscription(Clock, '/clock', self.on_clock,
                                      QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)

    def on_clock(self, msg):
        if self.recording:
            self.ticks.append(time.perf_counter())

    def on_diag(self, msg):
        for st in msg.status:
            if st.name.endswith('policy_node: policy'):
                self.diag = {kv.key: kv.value for kv in st.values}

    def spin_for(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        import rclpy
        rclpy.shutdown(context=self.ctx)


def stop_proc(p):
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def run_pair(args, target, executor, ckpt, act_dim, logs):
    import numpy as np
    mon = Monitor()
    log = open(os.path.join(logs, '%s-%s.log' % (target, executor)), 'w')
    composed = executor == 'composed'
    policy_params = {'checkpoint': ckpt, 'diagnostics_period': 0.5, 'watchdog_timeout': 5.0}
    if target == 'policy' and composed:  # sim_bridge + policy_node in one process (sim_policy)
        params = os.path.join(logs, 'sim_policy.yaml')
        with open(params, 'w') as f:  # JSON is YAML; per-node sections because both nodes declare `mode`
            json.dump({'sim_bridge': {'ros__parameters': bridge_params(args)},
                       'policy_node': {'ros__parameters': policy_params}}, f)
        cmd = [os.path.join(BIN, 'sim_policy'), '--ros-args', '--params-file', params, '--log-level', 'warn']
    elif target == 'policy':
        cmd = [os.path.join(BIN, 'policy_node'), '--ros-args', '-p', 'executor:=' + executor]
        for k, v in policy_params.items():
            cmd += ['-p', '%s:=%s' % (k, v)]
    else:
        cmd = [sys.executable, os.path.abspath(__file__), '--echo', '--act-dim', str(act_dim),
               '--executor', executor, '--env', args.env]
    resp = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    bridge = None
    try:
        mon.spin_for(60, until=lambda: mon.node.count_subscribers('joint_states') > 0 or resp.poll() is not None)
        if resp.poll() is not None:
            raise RuntimeError('%s exited: see %s' % (target, log.name))
        mon.spin_for(1.0)  # a policy node activates right after it subscribes
        if not composed:
            bp = bridge_params(args)
            bp['env_kwargs'] = "'%s'" % bp['env_kwargs']  # quoted: a YAML string, not a mapping
            bridge = subprocess.Popen(
                [os.path.join(BIN, 'sim_bridge'), '--ros-args', '--log-level', 'warn']
                + sum((['-p', '%s:=%s' % kv] for kv in bp.items()), []),
                stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        mon.recording = True
        mon.spin_for(60, until=lambda: len(mon.ticks) > 50)
        mon.spin_for(args.warmup)
        mon.ticks = array.array('d')
        # composed: one process; its CPU is reported as the bridge's, the responder's as 0
        bpid = bridge.pid if bridge is not None else resp.pid
        rcpu = (lambda: cpu_seconds(resp.pid)) if bridge is not None else (lambda: 0.0)
        c0 = (cpu_seconds(bpid), rcpu())
        t0 = time.perf_counter()
        mon.spin_for(args.seconds)
        t1 = time.perf_counter()
        c1 = (cpu_seconds(bpid), rcpu())
        mon.recording = False
        ticks = np.frombuffer(mon.ticks, dtype=np.float64)
        if ticks.size < 10:
            raise RuntimeError('the loop did not run: see %s' % log.name)
        rtt = np.diff(ticks) * 1e6
        n = ticks.size
        out = {'target': target, 'executor': executor, 'steps': int(n), 'steps_per_s': n / (t1 - t0),
               'rtt_p50_us': float(np.percentile(rtt, 50)), 'rtt_p99_us': float(np.percentile(rtt, 99)),
               'bridge_cpu_us_per_step': (c1[0] - c0[0]) / n * 1e6,
               'responder_cpu_us_per_step': (c1[1] - c0[1]) / n * 1e6, 'load_average': os.getloadavg()[0]}
        if target == 'policy':
            mon.spin_for(1.0, until=lambda: mon.diag)
            out['node_latency_p50_us'] = float(mon.diag.get('latency_p50_us', 'nan'))
            out['node_latency_p99_us'] = float(mon.diag.get('latency_p99_us', 'nan'))
            out['rejected'] = int(mon.diag.get('rejected_total', -1))
        return out
    finally:
        if bridge is not None:
            stop_proc(bridge)
        stop_proc(resp)
        log.close()
        mon.close()


def hopper_checkpoint(tmp):
    """The Hopper 400-300 TD3 actor (briefly trained: speed does not depend on how well it hops)."""
    run = os.path.join(tmp, 'hopper')
    subprocess.run([os.path.join(BIN, 'detctl'), 'train', '--algo', 'td3', '--env', 'Hopper-v5', '--run-dir', run,
                    '--no-progress', '--set', 'total_steps=300', '--set', 'learning_starts=150',
                    '--set', 'eval_every=1000000', '--set', 'eval_episodes=1', '--set', 'tensorboard=false',
                    '--set', 'save_replay=false'], check=True, capture_output=True, cwd=REPO)
    return os.path.join(run, 'final')


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--env', default='Hopper-v5')
    ap.add_argument('--checkpoint', help='actor to serve (default: train a short Hopper 400-300 TD3 run)')
    ap.add_argument('--seconds', type=float, default=8.0, help='measured seconds per run')
    ap.add_argument('--warmup', type=float, default=2.0)
    ap.add_argument('--executors', default='waitset,composed',
                    help='comma list of: waitset (policy_node default), single, events, multi (two processes: '
                         'sim_bridge + the responder), composed (one process: sim_policy, or the echo node '
                         'composed with the bridge the same way)')
    ap.add_argument('--repeats', type=int, default=3, help='interleaved repeats; medians are reported')
    ap.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--act-dim', type=int, default=3, help=argparse.SUPPRESS)
    ap.add_argument('--executor', default='single', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        return echo(args)
    import numpy as np
    dom = isolate_dds()
    tmp = tempfile.mkdtemp(prefix='bench_control_loop-')
    ckpt = args.checkpoint or hopper_checkpoint(tmp)
    from policies.checkpoint import load_manifest
    m = load_manifest(ckpt)
    act_dim = len(m['action_spec']['joints'])
    print('control loop: %s, actor %s hidden %s, ROS_DOMAIN_ID=%d, logs in %s' % (
        args.env, m['algo'], m['networks']['actor']['hidden'], dom, tmp), flush=True)
    runs = []
    executors = args.executors.split(',')
    for rep in range(args.repeats):  # interleaved, so slow drifts of the machine's load hit every variant
        for ex in executors:
            for target in ('policy', 'echo'):
                r = run_pair(args, target, ex, ckpt, act_dim, tmp)
                r['repeat'] = rep
                runs.append(r)
                print('  %-6s %-8s %6.0f steps/s  round trip p50 %5.0f us  p99 %5.0f us   CPU/step bridge %4.0f us, '
                      '%s %4.0f us%s  [load %.1f]' % (
                          target, ex, r['steps_per_s'], r['rtt_p50_us'], r['rtt_p99_us'], r['bridge_cpu_us_per_step'],
                          target, r['responder_cpu_us_per_step'],
                          '   (node: state->command p50 %.0f us p99 %.0f us, rejected %d)' % (
                              r['node_latency_p50_us'], r['node_latency_p99_us'], r['rejected'])
                          if target == 'policy' else '', r['load_average']), flush=True)
    keys = ('steps_per_s', 'rtt_p50_us', 'rtt_p99_us', 'bridge_cpu_us_per_step', 'responder_cpu_us_per_step')
    med = {}
    for ex in executors:
        for target in ('policy', 'echo'):
            rs = [r for r in runs if r['target'] == target and r['executor'] == ex]
            med[target, ex] = {k: float(np.median([r[k] for r in rs])) for k in keys}
    print('median over %d repeat(s):' % args.repeats)
    for (target, ex), m in med.items():
        print('  %-6s %-8s %6.0f steps/s  round trip p50 %5.0f us  p99 %5.0f us   CPU/step bridge %4.0f us, %s %4.0f us'
              % (target, ex, m['steps_per_s'], m['rtt_p50_us'], m['rtt_p99_us'], m['bridge_cpu_us_per_step'], target,
                 m['responder_cpu_us_per_step']))
    print('ratios (policy_node / bare echo, same executor):')
    for ex in executors:
        p, e = med['policy', ex], med['echo', ex]
        print('  %-8s steps/s %.2f   p50 %.2f   p99 %.2f   loop CPU/step %.2f   (targets: policy >= 1000 steps/s: %s, '
              'p99 <= 1.3x echo: %s)' % (ex, p['steps_per_s'] / e['steps_per_s'], p['rtt_p50_us'] / e['rtt_p50_us'],
                                         p['rtt_p99_us'] / e['rtt_p99_us'],
                                         # whole loop (bridge + responder): composed runs are one process
                                         (p['bridge_cpu_us_per_step'] + p['responder_cpu_us_per_step'])
                                         / (e['bridge_cpu_us_per_step'] + e['responder_cpu_us_per_step']),
                                         'yes' if p['steps_per_s'] >= 1000 else 'NO',
                                         'yes' if p['rtt_p99_us'] <= 1.3 * e['rtt_p99_us'] else 'NO'))
    if len(executors) > 1:
        print('policy_node in each layout vs the bare echo in every other one:')
        for ex in executors:
            for ee in executors:
                if ee != ex:
                    p, e = med['policy', ex], med['echo', ee]
                    print('  policy[%s] / echo[%s]: steps/s %.2f, p50 %.2f, p99 %.2f' % (
                        ex, ee, p['steps_per_s'] / e['steps_per_s'], p['rtt_p50_us'] / e['rtt_p50_us'],
                        p['rtt_p99_us'] / e['rtt_p99_us']))
    results = runs
    print(json.dumps({'env': args.env, 'load_average': os.getloadavg()[0], 'runs': results}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
