"""`detctl robustness CHECKPOINT`: the robustness matrix (policies.robustness), optionally with realtime rows.

The offline rows perturb the Gymnasium env directly. With `--realtime`, rows for the actor served over
topics are added: `sim_bridge` in realtime mode and `policy_node` as two processes over loopback DDS, each
with 0 and with N busy cores (processes spinning `while True: pass` beside them). The bridge is started
paused and resumed only once the policy node is active and matched, so each episode is driven by the policy
from its first step; the return is the bridge's own (`episodes` topic), the realtime factor is sim time over
wall time from each episode's first command.
"""
import json
import os
import shutil
import subprocess
import sys
import time

NAMESPACE = '/robustness'
# the bridge's /diagnostics values a realtime row quotes (with any nonzero stale/burst refusal count)
REPORTED_COUNTERS = ('steps', 'commands_received', 'period_overruns', 'steps_dropped')


def add_parser(sub):
    p = sub.add_parser('robustness', help='evaluate an actor under observation noise, action delay, mass and '
                       'friction changes (and realtime over topics): table, CSV and plot')
    p.add_argument('checkpoint', help='an actor checkpoint (a run\'s best / final, or a shipped actor folder)')
    p.add_argument('--episodes', type=int, default=5, help='episodes per row (perturbation)')
    p.add_argument('--seed', type=int, default=0, help='episode i is reset with seed + i, in every row')
    p.add_argument('--out', default=os.path.join('runs', 'robustness'),
                   help='folder for <env>.csv, <env>.md and <env>.png (default runs/robustness)')
    p.add_argument('--name', help='file stem (default: the env id)')
    p.add_argument('--realtime', action='store_true', help='also run the actor over topics against a realtime '
                   'sim_bridge (wall-clock: an episode lasts its simulated time)')
    p.add_argument('--busy-cores', default='0,2', help='with --realtime: one row per count of busy-loop '
                   'processes running beside it (default 0,2)')
    return p


def run(args):
    import gymnasium as gym
    import torch
    from policies.actor import load_actor
    from policies.checkpoint import load_manifest
    from policies.envs import make_env
    from policies import robustness
    if args.episodes < 1:
        print('detctl robustness: error: --episodes must be >= 1', file=sys.stderr)
        return 2
    try:
        busy = [int(x) for x in args.busy_cores.split(',') if x.strip()]
    except ValueError:
        busy = [-1]
    if any(b < 0 for b in busy):
        print('detctl robustness: error: --busy-cores takes counts >= 0 separated by commas, not %r'
              % args.busy_cores, file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # as `detctl eval` and policy_node: the same bytes in every row
    manifest = load_manifest(args.checkpoint)
    env_id, kwargs = manifest['env_id'], manifest.get('env_kwargs') or {}
    try:
        probe = make_env(env_id, kwargs)
    except gym.error.Error as e:
        print('detctl robustness: error: cannot make %s: %s' % (env_id, e), file=sys.stderr)
        return 2
    continuous, dt = isinstance(probe.action_space, gym.spaces.Box), getattr(probe.unwrapped, 'dt', None)
    probe.close()
    if not continuous:   # delays and effort are for continuous actions; the DQN family has `detctl eval`
        print('detctl robustness: error: %s acts on %s with discrete actions; the matrix is for continuous-action '
              'actors' % (manifest.get('algo'), env_id), file=sys.stderr)
        return 2
    policy = load_actor(args.checkpoint)
    print('%s (%s) on %s, %d episodes per row, seeds %d..%d' % (
        args.checkpoint, manifest.get('algo'), env_id, args.episodes, args.seed, args.seed + args.episodes - 1))
    print(robustness.HEADER, flush=True)
    log = lambda line: print(line, flush=True)  # noqa: E731
    result = robustness.evaluate_matrix(policy, lambda: make_env(env_id, kwargs), args.episodes, args.seed,
                                        log=log)
    status = 0
    if args.realtime:
        status = _add_realtime_rows(result, args, env_id, kwargs, dt, busy, log)
    title = '%s, actor %s, %d episodes per row' % (env_id, os.path.relpath(args.checkpoint), args.episodes)
    paths = robustness.write_outputs(result, args.out, args.name or env_id, title)
    with open(os.path.join(args.out, (args.name or env_id) + '.obs_std.json'), 'w') as f:
        json.dump({'checkpoint': args.checkpoint, 'env_id': env_id, 'seed': args.seed,
                   'obs_std': result['obs_std']}, f)
    print('wrote ' + ', '.join(paths))
    return status


def _add_realtime_rows(result, args, env_id, kwargs, dt, busy, log):
    """Append one realtime row per busy-core count; 1 (after a one-line error) if a run failed, else 0."""
    from policies import robustness
    try:
        from detctl_ros.ros_env import isolate_dds
        isolate_dds()
        nominal = result['rows'][0]['mean']
        for n in busy:
            load = os.getloadavg()[0]
            eps, counters = realtime_episodes(args.checkpoint, env_id, kwargs, args.episodes, args.seed, n)
            factor = sum(e['length'] for e in eps) * dt / sum(e['wall_s'] for e in eps)
            # the machine's own load decides these rows as much as the busy loops do: say what it was, and
            # how many commands the bridge refused or missed (a late command is not applied)
            note = 'realtime factor %.2f, load average %.1f before, %.1f after on %d cores; lengths %s%s' % (
                factor, load, os.getloadavg()[0], os.cpu_count(), '/'.join(str(e['length']) for e in eps),
                ''.join('; %s %s' % (k, v) for k, v in counters.items()
                        if k in REPORTED_COUNTERS or ('stale' in k or 'burst' in k) and v not in ('0', '0.0')))
            result['rows'].append(robustness.row('realtime, %d busy cores' % n, [e['return'] for e in eps],
                                                 nominal, note))
            log(robustness.format_row(result['rows'][-1]) + '  (%s)' % note)
    except ImportError as e:
        print('detctl robustness: error: --realtime needs rclpy and the ROS message packages: %s' % e,
              file=sys.stderr)
        return 1
    except (RuntimeError, TimeoutError) as e:   # the offline rows are still written
        print('detctl robustness: error: %s' % e, file=sys.stderr)
        return 1
    return 0


def _start(module, params, log_dir):
    cmd = [sys.executable, '-m', module, '--ros-args', '-r', '__ns:=' + NAMESPACE, '--log-level', 'warn']
    for k, v in params.items():
        cmd += ['-p', '%s:=%s' % (k, v)]
    with open(os.path.join(log_dir, module.rsplit('.', 1)[-1] + '.log'), 'w') as log:   # the child keeps it
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def realtime_episodes(checkpoint, env_id, env_kwargs, episodes, seed, busy_cores, timeout=None, bridge_params=None):
    """([episode summary dict, ...], the bridge's last /diagnostics values) of `episodes` realtime episodes of
    the actor served over topics (`bridge_params`: more sim_bridge parameters, e.g. a slower control_period)."""
    import tempfile
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.srv import GetState
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    from detctl_ros.ros_env import stop_process_group
    log_dir = tempfile.mkdtemp(prefix='detctl-robustness-')
    keep_logs = True   # until the run succeeded: the errors name the folder
    busy, procs = [], []
    rclpy.init()
    node = rclpy.create_node('detctl_robustness')
    got = []
    node.create_subscription(String, NAMESPACE + '/episodes', lambda m: got.append(json.loads(m.data)),
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    counters = {}

    def on_diagnostics(msg):
        for st in msg.status:
            if st.name == NAMESPACE + '/sim_bridge':
                counters.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)

    def spin_until(cond, seconds, what):
        end = time.monotonic() + seconds
        while not cond():
            for pr in procs:
                if pr.poll() is not None:
                    raise RuntimeError('%s exited with %s (log in %s)' % (pr.args[2], pr.returncode, log_dir))
            if time.monotonic() > end:
                raise TimeoutError('realtime run: %s within %.0f s (logs in %s)' % (what, seconds, log_dir))
            rclpy.spin_once(node, timeout_sec=0.05)

    def spin_for(seconds):
        end = time.monotonic() + seconds
        spin_until(lambda: time.monotonic() > end, seconds + 1, '')

    def call(client, request):
        spin_until(lambda: client.service_is_ready(), 30, 'no %s service' % client.srv_name)
        for _ in range(5):   # a first response can be lost before the server has matched our reader
            fut = client.call_async(request)
            end = time.monotonic() + 3
            while not fut.done() and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
            if fut.done():
                return fut.result()
        raise TimeoutError('no answer from %s' % client.srv_name)

    try:
        busy += [subprocess.Popen([sys.executable, '-c', 'while True: pass'], start_new_session=True)
                 for _ in range(busy_cores)]
        policy = _start('detctl_ros.policy_node', {'checkpoint': checkpoint}, log_dir)
        procs.append(policy)
        get_state = node.create_client(GetState, NAMESPACE + '/policy_node/get_state')
        spin_until(lambda: get_state.service_is_ready(), 60, 'policy_node up')
        end = time.monotonic() + 60
        while call(get_state, GetState.Request()).current_state.label != 'active':
            if time.monotonic() > end:
                raise TimeoutError('policy_node not active within 60 s (log in %s)' % log_dir)
            spin_for(0.2)
        params = {'env': env_id, 'seed': seed, 'mode': 'realtime', 'start_paused': 'true', **(bridge_params or {})}
        if env_kwargs:  # YAML-quoted so the JSON object arrives as the string parameter it is
            params['env_kwargs'] = "'%s'" % json.dumps(env_kwargs).replace("'", "''")
        procs.append(_start('detctl_ros.sim_bridge_node', params, log_dir))
        # the policy's command publisher and the bridge's state publisher matched before the first step
        spin_until(lambda: node.count_publishers(NAMESPACE + '/episodes') > 0 and node.count_subscribers(
            NAMESPACE + '/effort_controller/commands') > 0 and node.count_subscribers(
            NAMESPACE + '/joint_states') > 0, 60, 'sim_bridge and policy_node matched')
        spin_for(0.5)  # both ends of each match have seen each other
        if not call(node.create_client(Trigger, NAMESPACE + '/resume'), Trigger.Request()).success:
            raise RuntimeError('sim_bridge refused to resume (log in %s)' % log_dir)
        spin_until(lambda: len(got) >= episodes, timeout or 120 + 10 * 60 * episodes,
                   '%d episodes' % episodes)
        spin_for(1.5)   # the bridge's next diagnostics (1 s period) count the last episode's commands too
        keep_logs = False
    finally:
        for pr in procs:   # the policy first: it publishes zero effort on SIGINT
            try:
                if pr.poll() is None:
                    stop_process_group(pr, timeout=10)
            except ProcessLookupError:   # exited meanwhile
                pass
        for pr in busy:
            pr.kill()
            pr.wait()
        node.destroy_node()
        rclpy.try_shutdown()   # a Ctrl-C has shut the context down already
        if not keep_logs:
            shutil.rmtree(log_dir, ignore_errors=True)
    return got[:episodes], counters
