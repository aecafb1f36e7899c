"""Realtime mode of sim_bridge at the env's own rate: real-time factor, tick lateness, overruns.

Starts the bridge (mode realtime) as a subprocess and a subscriber on joint_states (so publishing costs
what it costs with a consumer), then prints the bridge's own /diagnostics figures every window.

    .venv/bin/python benchmarks/bench_bridge_realtime.py --env Hopper-v5 --seconds 10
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

KEYS = ('realtime_factor', 'realtime_factor_total', 'period_overruns', 'steps_dropped', 'tick_late_p50_ms',
        'tick_late_max_ms', 'steps')


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--env', default='Hopper-v5')
    ap.add_argument('--env-kwargs', default='{"terminate_when_unhealthy": false}')
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--window', type=float, default=2.0)
    args = ap.parse_args()
    dom = isolate_dds()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    bridge = subprocess.Popen(
        [sys.executable, '-m', 'detctl_ros.sim_bridge_node', '--ros-args', '-r', '__ns:=/bench_rt', '-p',
         f'env:={args.env}', '-p', 'mode:=realtime', '-p', f"env_kwargs:='{args.env_kwargs}'", '-p',
         f'diagnostics_period:={args.window}', '--log-level', 'warn'], cwd=REPO, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('bench_realtime')
    got = {'states': 0, 'diag': []}
    node.create_subscription(JointState, '/bench_rt/joint_states', lambda m: got.__setitem__(
        'states', got['states'] + 1), QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def on_diag(msg):
        for st in msg.status:
            if st.name == '/bench_rt/sim_bridge':
                vals = {kv.key: kv.value for kv in st.values}
                got['diag'].append({k: float(vals[k]) for k in KEYS})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    try:
        end = time.monotonic() + args.seconds + 5.0  # startup
        while time.monotonic() < end and len(got['diag']) < args.seconds / args.window + 1:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        stop_process_group(bridge)
    windows = [d for d in got['diag'] if d['steps'] > 0][1:]  # the first window includes start-up
    for d in windows:
        print(f"real-time factor {d['realtime_factor']:.4f} (overall {d['realtime_factor_total']:.4f}), "
              f"tick late p50 {d['tick_late_p50_ms']:.2f} ms max {d['tick_late_max_ms']:.1f} ms, "
              f"overruns {d['period_overruns']:.0f}, dropped {d['steps_dropped']:.0f}, steps {d['steps']:.0f}")
    print(json.dumps({'env': args.env, 'domain': dom, 'load_average': os.getloadavg()[0],
                      'states_received': got['states'], 'last': windows[-1] if windows else None}))
    node.destroy_node()
    rclpy.shutdown()
    return 0 if windows else 1


if __name__ == '__main__':
    sys.exit(main())
