"""The main job (`make demo`): a trained actor drives the simulator over ROS 2 topics.

`sim_bridge` (lockstep or realtime) and `policy_node` run as separate processes over loopback DDS; this
process watches the topics, prints each episode's return next to offline `detctl eval`'s for the same seed,
the control latency (state seen -> command seen) p50/p99 and the loop rate, then stops the policy node
(which must publish zero effort) and the bridge.

Lockstep: each return must equal `detctl eval`'s bit for bit. Realtime: the bridge holds its first state until
the policy answers it (wait_for_commander), only episodes the policy drove from first to last step count
(`uncommanded_steps` 0 in the bridge's summary), each must reach REALTIME_MIN_FRACTION of `detctl eval`'s
return, and the bridge's real-time factor and period overruns are printed.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ACTORS = os.path.join(REPO, 'results', 'actors')
# realtime over topics is not bit-exact (the command for a state lands in the step after it only if it comes
# within the period); an episode still counts as served well at this fraction of the offline return
REALTIME_MIN_FRACTION = 0.9


def shipped_actor(env_id):
    path = os.path.join(ACTORS, env_id)
    return path if os.path.exists(os.path.join(path, 'manifest.json')) else None


def quick_actor(env_id):
    """No shipped actor for this env: train a small TD3 one (cached under runs/demo/)."""
    run = os.path.join(REPO, 'runs', 'demo', env_id)
    final = os.path.join(run, 'final')
    if not os.path.exists(os.path.join(final, 'manifest.json')):
        print('[demo] no shipped actor for %s: training a quick TD3 actor into %s' % (env_id, run), flush=True)
        subprocess.run([sys.executable, '-m', 'detctl_ros.cli', 'train', '--algo', 'td3', '--env', env_id,
                        '--run-dir', run, '--set', 'save_replay=false'], check=True)
    return final


def offline_returns(checkpoint, seeds):
    """`detctl eval`'s return for each seed (same code path as the CLI)."""
    from policies.evaluate import run_episode
    from policies.registry import algo_module
    from policies.checkpoint import load_manifest
    import torch
    torch.set_num_threads(1)  # as policy_node and `detctl eval`: batch-1 matmuls round by thread count
    manifest = load_manifest(checkpoint)
    module = algo_module(manifest['algo'])
    policy = module.load_policy(checkpoint)
    env = module.make_eval_env(manifest)
    out = [run_episode(policy, env, seed=s, action_spec=policy.action_spec)[0] for s in seeds]
    env.close()
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--env', default='Hopper-v5')
    p.add_argument('--checkpoint', help='actor checkpoint (default: results/actors/<env>)')
    p.add_argument('--episodes', type=int, default=3)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--video', metavar='OUT.mp4', help='also render the first episode offline to a video')
    p.add_argument('--timeout', type=float, default=300.0)
    args = p.parse_args(argv)

    from detctl_ros.ros_env import isolate_dds
    domain = isolate_dds()
    checkpoint = args.checkpoint or shipped_actor(args.env) or quick_actor(args.env)
    print('[demo] %s | actor %s | %s | ROS_DOMAIN_ID=%d (localhost only)' % (
        args.env, os.path.relpath(checkpoint, os.getcwd()), args.mode, domain), flush=True)

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray, String

    procs = []

    def start(module, *params):
        cmd = [sys.executable, '-m', module, '--ros-args', '--log-level', 'warn']
        for k, v in params:
            cmd += ['-p', '%s:=%s' % (k, v)]
        procs.append(subprocess.Popen(cmd))
        return procs[-1]

    rclpy.init()
    node = rclpy.create_node('detctl_demo')
    episodes, state_seen, latency, last_cmd = [], {}, [], [None]
    last_state, answered = [None], set()  # newest stamp seen; stamps whose command was already timed
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

    def on_state(msg):
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        state_seen.setdefault(key, time.perf_counter())
        last_state[0] = key

    def on_cmd(msg):
        last_cmd[0] = np.array(msg.data)
        key = last_state[0]
        if key in state_seen and key not in answered:
            answered.add(key)
            latency.append(time.perf_counter() - state_seen[key])

    node.create_subscription(JointState, 'joint_states', on_state, qos)
    node.create_subscription(Float64MultiArray, 'effort_controller/commands', on_cmd, qos)
    node.create_subscription(String, 'episodes', lambda m: episodes.append(json.loads(m.data)), QoSProfile(depth=100))
    bridge_diag = {}  # the bridge's newest /diagnostics values

    def on_diag(msg):
        for st in msg.status:
            if st.name == '/sim_bridge':
                bridge_diag.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

    def driven():
        # realtime: an episode with zero-effort steps (no command in time) was not the policy's alone
        return [e for e in episodes if not e.get('uncommanded_steps')]

    # the env as the actor was trained on it (its observation blocks, termination, ...): the manifest's kwargs
    from policies.checkpoint import load_manifest
    kwargs = load_manifest(checkpoint).get('env_kwargs') or {}
    extra = [('env_kwargs', "'%s'" % json.dumps(kwargs).replace("'", "''"))] if kwargs else []
    bridge = start('detctl_ros.sim_bridge_node', ('env', args.env), ('seed', args.seed), ('mode', args.mode),
                   *extra)
    policy = start('detctl_ros.policy_node', ('checkpoint', checkpoint))
    t0 = time.time()
    status = 0
    try:
        while len(driven()) < args.episodes:
            rclpy.spin_once(node, timeout_sec=0.1)
            for pr in procs:
                if pr.poll() is not None:
                    raise RuntimeError('%s exited with %s' % (pr.args[2], pr.returncode))
            if time.time() - t0 > args.timeout:
                raise TimeoutError('demo did not finish %d episodes in %.0f s' % (args.episodes, args.timeout))
    except (RuntimeError, TimeoutError) as e:
        print('[demo] error: %s' % e, file=sys.stderr)
        status = 1
    finally:
        # Stop the actor first: on SIGINT it must publish zero effort. The bridge goes once that is seen (the
        # policy then waits up to 1 s for its readers' acks; a bridge left running meanwhile warns of no command).
        last_cmd[0] = None
        policy.send_signal(signal.SIGINT)
        end = time.time() + 10
        while policy.poll() is None and time.time() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
            if last_cmd[0] is not None and not np.any(last_cmd[0]):
                break
        for _ in range(4):
            rclpy.spin_once(node, timeout_sec=0.05)
        bridge.send_signal(signal.SIGINT)
        for pr in procs:
            try:
                pr.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pr.kill()
        node.destroy_node()
        rclpy.shutdown()
    if status:
        return status

    skipped = [e for e in episodes if e.get('uncommanded_steps')]
    if skipped:
        print('[demo] not counted (steps with zero effort for lack of a command): %s' % ', '.join(
            'episode %d (%d of %d steps)' % (e['episode'], e['uncommanded_steps'], e['length']) for e in skipped))
    eps = driven()[:args.episodes]
    offline = offline_returns(checkpoint, [e['seed'] for e in eps])
    rows = [('episode', 'seed', 'length', 'return (topics)', 'return (eval)', 'match')]
    below = 0
    for e, off in zip(eps, offline):
        if e['return'] == off:
            match = 'exact'
        else:
            frac = e['return'] / off if off else float('nan')
            ok = args.mode == 'realtime' and frac >= REALTIME_MIN_FRACTION
            below += args.mode == 'realtime' and not ok
            match = 'diff %.3g (%.1f %% of eval%s)' % (e['return'] - off, 100 * frac, '' if ok else ', TOO LOW')
        rows.append((str(e['episode']), str(e['seed']), str(e['length']), '%.3f' % e['return'], '%.3f' % off, match))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    print()
    for r in rows:  # columns as wide as their widest cell: episode seeds past 0 have ten digits
        print('  '.join(c.ljust(w) for c, w in zip(r, widths)) + '  ' + r[-1])
    lat = np.array(latency) * 1e6
    print('\ncontrol latency (state seen -> command seen, this observer): p50 %.0f us, p99 %.0f us over %d steps'
          % (np.percentile(lat, 50), np.percentile(lat, 99), len(lat)))
    # timed by the bridge (each episode's first command to its end: not the policy process's start-up), not
    # by this observer, which a loaded machine may starve
    steps, wall = sum(e['length'] for e in eps), sum(e['wall_s'] for e in eps)
    print('control loop: %d steps in %.1f s = %.0f steps/s (%s, timed by sim_bridge)' % (
        steps, wall, steps / wall, args.mode))
    if args.mode == 'realtime':
        def factor(key):
            try:
                return '%.3f' % float(bridge_diag[key])
            except (KeyError, ValueError):
                return '?'
        print('realtime: factor %s over the last 2 s, %s overall; %s period overruns, %s steps dropped, %s '
              'commands superseded (sim_bridge /diagnostics)' % (
                  factor('realtime_factor'), factor('realtime_factor_total'), *(bridge_diag.get(k, '?') for k in (
                      'period_overruns', 'steps_dropped', 'commands_superseded'))))
        if below:
            print('[demo] %d of %d realtime episodes below %.0f %% of detctl eval\'s return'
                  % (below, len(eps), 100 * REALTIME_MIN_FRACTION), file=sys.stderr)
    zero = last_cmd[0] is not None and not np.any(last_cmd[0])
    print('stop: last command after SIGINT %s' % ('is zero effort' if zero else 'is NOT zero: %s' % last_cmd[0]))
    if args.video:
        os.environ.setdefault('MUJOCO_GL', 'osmesa')
        from detctl_ros.cli import main as detctl
        detctl(['eval', checkpoint, '--episodes', '1', '--seed', str(eps[0]['seed']), '--video', args.video])
    return 0 if zero and not below else 1


if __name__ == '__main__':
    sys.exit(main())
