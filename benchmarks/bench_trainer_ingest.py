"""trainer_node ingest: transitions/s taken in with no loss, and updates/s while ingesting.

Loop mode: N lockstep sim_bridge + policy_node (explore) pairs in namespaces /b0..,
one trainer_node learning TD3 from all of them at utd 1 with no pacing (the bridges run as fast as the
machine lets them). Over a measurement window it reads the trainer's and the bridges' /diagnostics; after
it, the explorers are stopped and the trainer's per-source `received` is compared with each bridge's own
transition count, so "no loss" is checked, not assumed.

Flood mode (--flood): the trainer's own ceiling, without the sims competing for the CPU: this process
publishes pre-packed transitions on N topics as fast as it can (or at --rate per topic) and checks what
the trainer received.

    .venv/bin/python benchmarks/bench_trainer_ingest.py --bridges 1 4 --seconds 30
    .venv/bin/python benchmarks/bench_trainer_ingest.py --flood --bridges 1 4 --seconds 15

As a soak (--sample-every): the trainer's RSS, replay size and update count sampled through a long window;
reported are its RSS growth beyond what the replay's new rows take and the update rate in the first vs the
last 10 % of the window:

    .venv/bin/python benchmarks/bench_trainer_ingest.py --bridges 4 --seconds 1800 --sample-every 30 \\
        --json results/fleet/trainer_soak.json

Measured 2026-12-14 on this 2-core machine, shared with other jobs (1-min load 7-12), InvertedPendulum-v5,
TD3 64-64 batch 128 at utd 1:
- loop, 1 bridge: 532 transitions/s, 0 lost, 162 updates/s while ingesting (trainer 64 % of a core);
- loop, 4 bridges: 587 transitions/s in all (120-171 each), 0 lost, 49 updates/s (the 8 sim/explorer
  processes take the CPU; the learner gets 33 %) -- the loops, not the trainer, are the limit here;
- flood, no learning: 1 topic 2000/s lossless, 4000/s loses 61 % (one reliable reader/writer pair tops
  out between the two); 4 topics x 1000/s = 4000/s lossless (69 % of a core);
- flood, learning: 4 topics x 500/s = 2000/s lossless with 138 updates/s.
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from detctl_ros.ros_env import isolate_dds  # noqa: E402 - importable once sys.path names the checkout

BIN = os.path.dirname(sys.executable)
ENV_ID = 'InvertedPendulum-v5'
SETS = "['hidden=[64,64]','batch_size=128','learning_starts=1000','actor_lr=0.001','critic_lr=0.001']"


def cpu_seconds(pid):
    with open('/proc/%d/stat' % pid) as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_mb(pid):
    with open('/proc/%d/status' % pid) as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def replay_row_bytes():
    """Bytes one transition takes in the trainer's replay (its arrays are allocated zeroed, so a row becomes
    resident when it is first written)."""
    import gymnasium as gym
    from policies.buffers import ReplayBuffer
    env = gym.make(ENV_ID)
    b = ReplayBuffer(1, env.observation_space.shape[0], env.action_space.shape[0])
    return sum(a.nbytes for a in (b.obs, b.next_obs, b.act, b.rew, b.done))


def soak_summary(samples):
    """The trainer over a long window: RSS growth beyond what the replay's new rows take, and the update rate
    in the first vs the last 10 % of the window."""
    import numpy as np
    t = np.array([x['t'] for x in samples], float)
    total = t[-1]
    first = [x for x in samples if x['t'] <= 0.1 * total + 1e-9]
    last = [x for x in samples if x['t'] >= 0.9 * total - 1e-9]

    def rate(part):
        return (part[-1]['updates'] - part[0]['updates']) / (part[-1]['t'] - part[0]['t']) if len(part) > 1 and \
            part[-1]['t'] > part[0]['t'] else float('nan')
    row = replay_row_bytes()
    rss_growth = samples[-1]['rss_mb'] - samples[0]['rss_mb']
    replay_growth = (samples[-1]['replay_size'] - samples[0]['replay_size']) * row / 2 ** 20
    return {'soak_samples': samples, 'rss_mb_start_end': [round(samples[0]['rss_mb'], 1),
                                                          round(samples[-1]['rss_mb'], 1)],
            'replay_rows_added': samples[-1]['replay_size'] - samples[0]['replay_size'], 'replay_row_bytes': row,
            'rss_growth_beyond_replay_mb': round(rss_growth - replay_growth, 2),
            'rss_growth_beyond_replay_mb_per_hour': round((rss_growth - replay_growth) * 3600 / total, 2),
            'updates_per_s_first_last': [round(rate(first), 1), round(rate(last), 1)]}


def start(args, log):
    return subprocess.Popen([os.path.join(BIN, args[0])] + args[1:], stdout=log, stderr=subprocess.STDOUT,
                            env=dict(os.environ))


def stop(p, sig=signal.SIGINT):
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class Diag:
    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('bench_trainer_probe')
        self.values = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 100)

    def _on(self, msg):
        for st in msg.status:
            self.values[st.name] = {kv.key: kv.value for kv in st.values}

    def get(self, name, key, default=-1):
        try:
            return int(self.values[name][key])
        except (KeyError, ValueError):
            return default

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
            if until is not None and until():
                return True
        return until() if until else True


def run_case(n, args, diag, workdir, flood):
    ns = ['/b%d' % i for i in range(n)]
    run_dir = os.path.join(workdir, 'flood%d' % n if flood else 'loop%d' % n)
    logs = open(os.path.join(workdir, 'case%d.log' % n), 'w')
    sources = '[' + ','.join("'%s'" % s for s in ns) + ']'
    tparams = ['-p', 'env:=' + ENV_ID, '-p', 'algo:=td3', '-p', 'set:=' + SETS, '-p', 'sources:=' + sources,
               '-p', 'run_dir:=' + run_dir, '-p', 'persist_period:=0.0', '-p', 'checkpoint_every:=1000',
               '-p', 'diagnostics_period:=1.0']
    if flood and not args.learn:
        tparams += ['-p', 'learning_starts:=1000000000']
    trainer = start(['trainer_node', '--ros-args'] + tparams, logs)
    procs, explorers = [trainer], []
    tname = '/trainer: trainer'
    try:
        latest = os.path.join(run_dir, 'checkpoints', 'latest', 'manifest.json')
        while not os.path.exists(latest):
            if trainer.poll() is not None:
                raise RuntimeError('trainer exited; see %s' % logs.name)
            time.sleep(0.2)
        if flood:
            return flood_case(ns, args, diag, trainer, procs)
        for i, s in enumerate(ns):
            procs.append(start(['sim_bridge', '--ros-args', '-r', '__ns:=' + s, '-p', 'env:=' + ENV_ID, '-p',
                                'seed:=%d' % i, '-p', 'clock_topic:=clock'], logs))
            e = start(['policy_node', '--ros-args', '-r', '__ns:=' + s, '-p', 'checkpoint:=' + os.path.dirname(latest),
                       '-p', 'mode:=explore', '-p', 'explore_sigma:=0.5', '-p', 'explore_seed:=%d' % i, '-p',
                       'follow_topic:=/trainer/new_policy', '-p', 'watchdog_timeout:=0.0'], logs)
            procs.append(e)
            explorers.append(e)
        # warm-up: every source flowing and the learner past learning_starts
        ok = diag.spin(180, lambda: diag.get(tname, 'updates') > 200 and all(
            diag.get('/trainer: source ' + s, 'received') > 0 for s in ns))
        if not ok:
            raise RuntimeError('no steady state within 180 s; see %s' % logs.name)
        r0 = {s: diag.get('/trainer: source ' + s, 'received') for s in ns}
        u0, c0, t0 = diag.get(tname, 'updates'), cpu_seconds(trainer.pid), time.monotonic()
        samples = []
        while True:
            samples.append({'t': round(time.monotonic() - t0, 2), 'rss_mb': rss_mb(trainer.pid),
                            'replay_size': diag.get(tname, 'replay_size'), 'updates': diag.get(tname, 'updates'),
                            'received': diag.get(tname, 'received_total')})
            left = args.seconds - (time.monotonic() - t0)
            if left <= 0:
                break
            diag.spin(min(left, args.sample_every) if args.sample_every > 0 else left)
        dt = time.monotonic() - t0
        r1 = {s: diag.get('/trainer: source ' + s, 'received') for s in ns}
        u1, c1 = diag.get(tname, 'updates'), cpu_seconds(trainer.pid)
        for e in explorers:
            stop(e)
        diag.spin(3.0)
        lost = {}
        for s in ns:
            published = diag.get('%s/sim_bridge' % s, 'index')
            diag.spin(5.0, lambda: diag.get('/trainer: source ' + s, 'received') >= published)
            lost[s] = published - diag.get('/trainer: source ' + s, 'received')
        total = sum(r1[s] - r0[s] for s in ns)
        return {'mode': 'loop', 'bridges': n, 'seconds': round(dt, 1), 'transitions_per_s': round(total / dt, 1),
                'per_bridge_per_s': [round((r1[s] - r0[s]) / dt, 1) for s in ns], 'lost': lost,
                'updates_per_s': round((u1 - u0) / dt, 1), 'trainer_cpu_percent': round(100 * (c1 - c0) / dt, 1),
                'missing_reported': {s: diag.get('/trainer: source ' + s, 'missing') for s in ns},
                **(soak_summary(samples) if args.sample_every > 0 else {})}
    finally:
        for p in reversed(procs):
            stop(p)
        logs.close()


def flood_case(ns, args, diag, trainer, procs):
    """Publish pre-packed transitions from this process on every source topic, round robin."""
    import numpy as np
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from detctl_ros.transition_msg import make_transition_msg, pack_into
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [diag.node.create_publisher(Float64MultiArray, s + '/transitions', qos) for s in ns]
    diag.spin(30, lambda: all(p.get_subscription_count() > 0 for p in pubs))
    rng = np.random.default_rng(0)
    msgs = []
    for i in range(2000):
        m = make_transition_msg(4, 1)
        pack_into(m, rng.normal(size=4), rng.uniform(-3, 3, 1), 1.0, rng.normal(size=4), False, False, 0, i, i, i)
        msgs.append(m)
    sent = 0
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    c0, t0 = cpu_seconds(trainer.pid), time.monotonic()
    u0 = diag.get('/trainer: trainer', 'updates')
    nxt = t0
    while time.monotonic() - t0 < args.seconds:
        for p in pubs:
            m = msgs[sent % len(msgs)]
            m.data[-2] = float(sent)  # the index (episode/step stay dummy)
            p.publish(m)
        sent += 1
        if period:
            nxt += period
            while time.monotonic() < nxt:
                time.sleep(max(0.0, nxt - time.monotonic()))
    dt = time.monotonic() - t0
    diag.spin(10.0, lambda: all(diag.get('/trainer: source ' + s, 'received') >= sent for s in ns))
    c1 = cpu_seconds(trainer.pid)
    got = {s: diag.get('/trainer: source ' + s, 'received') for s in ns}
    return {'mode': 'flood', 'bridges': len(ns), 'seconds': round(dt, 1),
            'offered_per_s': round(sent * len(ns) / dt, 1), 'received': got, 'sent_per_source': sent,
            'lost': {s: sent - got[s] for s in ns}, 'learning': bool(args.learn),
            'updates_per_s': round((diag.get('/trainer: trainer', 'updates') - u0) / dt, 1),
            'trainer_cpu_percent': round(100 * (c1 - c0) / dt, 1)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bridges', type=int, nargs='+', default=[1, 4])
    ap.add_argument('--seconds', type=float, default=30.0, help='measurement window per case')
    ap.add_argument('--flood', action='store_true', help='synthetic publisher instead of bridge+explorer loops')
    ap.add_argument('--rate', type=float, default=0.0, help='--flood: messages/s per topic (0 = as fast as possible)')
    ap.add_argument('--learn', action='store_true', help='--flood: learn while ingesting (default: ingest only)')
    ap.add_argument('--sample-every', type=float, default=0.0, help='loop mode, a soak: seconds between samples of '
                    "the trainer's RSS, replay size and updates over the window (0 = none)")
    ap.add_argument('--json', help='also write the results to this file')
    args = ap.parse_args()
    dom = isolate_dds()
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    workdir = tempfile.mkdtemp(prefix='bench_trainer_')
    diag = Diag()
    results = []
    try:
        for n in args.bridges:
            r = run_case(n, args, diag, workdir, args.flood)
            r['load_avg_1min'] = round(os.getloadavg()[0], 2)
            print(json.dumps(r), flush=True)
            results.append(r)
    finally:
        diag.node.destroy_node()
        diag.rclpy.shutdown()
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'domain': dom, 'cpus': os.cpu_count(), 'results': results}, f, indent=2)
    shutil.rmtree(workdir, ignore_errors=True)


if __name__ == '__main__':
    main()
