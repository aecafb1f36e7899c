"""Lockstep speed of sim_bridge over real topics: bridge process + a bare rclpy responder process.

The responder answers each new joint_states stamp once with a fixed effort (the protocol a policy node
follows) and times state -> next state. Prints lockstep steps/s and round-trip p50/p99, where the round
trip is (command published -> next state received) as seen by the responder.

    .venv/bin/python benchmarks/bench_bridge_lockstep.py --env Hopper-v5 --steps 5000
    .venv/bin/python benchmarks/bench_bridge_lockstep.py --responder-loop waitset   # lightest responder

CPU per step (bridge and responder, from /proc) is printed too: on a shared 2-core machine the wall-clock
rate mostly measures the other load (the load average is printed with it).
"""
import argparse
import json
import os
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from detctl_ros.ros_env import isolate_dds, stop_process_group  # noqa: E402 - importable once sys.path names the checkout


def cpu_seconds(pid):
    """utime + stime of a process (Linux /proc), to report CPU per step even on a loaded machine."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def responder(args):
    import array

    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node('bench_responder')
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', qos)
    cmd = Float64MultiArray()
    cmd.data = array.array('d', [0.0] * args.act_dim)
    st = {'last': None, 'sent': None, 'rtt': [], 'n': 0, 't0': None}

    def on_state(msg):
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp == st['last']:
            return  # republished state: already answered
        now = time.perf_counter()
        if st['sent'] is not None:
            st['rtt'].append(now - st['sent'])
        if st['t0'] is None:
            st['t0'] = now
        st['last'] = stamp
        st['n'] += 1
        st['sent'] = time.perf_counter()
        pub.publish(cmd)

    sub = node.create_subscription(JointState, 'joint_states', on_state, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if args.responder_loop == 'waitset':
        # the same minimal wait as the bridge's lockstep loop: a wait set holding only the subscription
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        ctx = node.context
        wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, ctx.handle)

        def spin_once():
            with sub.handle, ctx.handle:
                wait_set.clear_entities()
                wait_set.add_subscription(sub.handle)
                wait_set.wait(100_000_000)
                got = sub.handle.take_message(sub.msg_type, sub.raw) \
                    if wait_set.get_ready_entities('subscription') else None
            if got is not None:
                on_state(got[0])
    else:
        def spin_once():
            ex.spin_once(timeout_sec=0.1)
    deadline = time.monotonic() + args.timeout
    while st['n'] < args.steps + args.warmup and time.monotonic() < deadline:
        spin_once()
        if st['n'] >= args.warmup and st.get('tw') is None:
            st['tw'] = time.perf_counter()
            st['rtt'] = []
            st['n_w'] = st['n']
            st['cpu_w'] = (time.process_time(), cpu_seconds(args.bridge_pid))
    t1 = time.perf_counter()
    n = st['n'] - st.get('n_w', 0)
    cpu_r, cpu_b = time.process_time(), cpu_seconds(args.bridge_pid)
    rtt = np.array(st['rtt']) * 1e6
    out = {'env': args.env, 'responder': args.responder_loop, 'steps': n,
           'steps_per_s': n / (t1 - st['tw']) if st.get('tw') else 0.0,
           'rtt_p50_us': float(np.percentile(rtt, 50)) if len(rtt) else None,
           'rtt_p99_us': float(np.percentile(rtt, 99)) if len(rtt) else None,
           'bridge_cpu_us_per_step': (cpu_b - st['cpu_w'][1]) / max(n, 1) * 1e6 if st.get('tw') else None,
           'responder_cpu_us_per_step': (cpu_r - st['cpu_w'][0]) / max(n, 1) * 1e6 if st.get('tw') else None,
           'load_average': os.getloadavg()[0]}
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--env', default='Hopper-v5')
    ap.add_argument('--steps', type=int, default=5000)
    ap.add_argument('--warmup', type=int, default=200)
    ap.add_argument('--timeout', type=float, default=120.0)
    ap.add_argument('--responder', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--act-dim', type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument('--bridge-pid', type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument('--responder-loop', choices=['executor', 'waitset'], default='executor',
                    help="responder: a plain rclpy node spun by SingleThreadedExecutor, or a bare wait set")
    ap.add_argument('--profile', default='', help='write a cProfile of the bridge process to this file')
    args = ap.parse_args()
    if args.responder:
        return responder(args)
    dom = isolate_dds()
    import gymnasium as gym
    args.act_dim = int(gym.make(args.env).action_space.shape[0])
    prof = ['-m', 'cProfile', '-o', args.profile] if args.profile else []
    bridge = subprocess.Popen([sys.executable] + prof + ['-m', 'detctl_ros.sim_bridge_node', '--ros-args', '-p',
                               f'env:={args.env}', '-p', 'max_episode_steps:=1000000', '--log-level', 'warn'],
                              cwd=REPO, start_new_session=True)
    try:
        r = subprocess.run([sys.executable, __file__, '--responder', '--env', args.env, '--steps', str(args.steps),
                            '--warmup', str(args.warmup), '--timeout', str(args.timeout),
                            '--act-dim', str(args.act_dim), '--bridge-pid', str(bridge.pid),
                            '--responder-loop', args.responder_loop], cwd=REPO, capture_output=True, text=True,
                           timeout=args.timeout + 60)
    finally:
        stop_process_group(bridge)
    if r.returncode or not r.stdout.strip():
        print(r.stdout, r.stderr, file=sys.stderr)
        return 1
    res = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"sim_bridge lockstep {res['env']}, {res['responder']} responder (ROS_DOMAIN_ID={dom}): "
          f"{res['steps']} steps, "
          f"{res['steps_per_s']:.0f} steps/s, round trip p50 {res['rtt_p50_us']:.0f} us, "
          f"p99 {res['rtt_p99_us']:.0f} us; CPU per step: bridge {res['bridge_cpu_us_per_step']:.0f} us, "
          f"responder {res['responder_cpu_us_per_step']:.0f} us (load average {res['load_average']:.1f})")
    print(json.dumps(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
