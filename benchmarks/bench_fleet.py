"""Fleet throughput: transitions/s into one trainer_node from 1, 2, 4, 8 lockstep bridges, across simulated
hosts (network namespaces, test/netns.py) and on loopback, with the trainer's update rate beside it.

Each case: one trainer (TD3 64-64, batch 128, utd 1, no pacing: live-robot settings) and N sim_bridge +
policy_node (explore) pairs, the bridges flow-controlled by the trainer (transitions_window). netns: the
trainer on host c, the bridges alternately on hosts a and b, every transition over the virtual link;
loopback: the same processes in this namespace (LOCALHOST discovery), with Fast DDS's default transports
(shared memory between processes: not what two hosts have) or, loopback-udp, UDPv4 only (what the netns
case uses on every host, so the difference to it is the link and the bridge device). A probe (test/fleet_probe.py, on
host c or here) records /diagnostics. After a warm-up (every source flowing, learning started) it counts
over --seconds: transitions received by the trainer, updates, the trainer's CPU; then it stops the
explorers (the lockstep bridges stop stepping) and compares each bridge's own transition count with what
the trainer received: the `lost` column is measured, not assumed.

    nice -n 10 .venv/bin/python benchmarks/bench_fleet.py --bridges 1 2 4 8 --seconds 20 \\
        --markdown results/fleet/throughput.md

Needs root for the namespaces (else: --modes loopback).
"""
import argparse
import json
import os
import platform
import shutil
import signal
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, 'test')]

from detctl_ros.ros_env import isolate_dds  # noqa: E402
from bench_trainer_ingest import cpu_seconds  # noqa: E402

SETS = ['hidden=[64,64]', 'batch_size=128', 'learning_starts=1000', 'actor_lr=0.001', 'critic_lr=0.001']
PROBE = [sys.executable, os.path.join(REPO, 'test', 'fleet_probe.py')]
MODES = ('netns', 'loopback-udp', 'loopback')


class Placement:
    """Where a fleet member runs: on a simulated host (netns) or here (loopback)."""

    def __init__(self, mode):
        self.mode = mode
        self.hosts = None
        self.procs = []
        if mode == 'netns':
            import netns
            reason = netns.unavailable_reason()
            if reason:
                raise SystemExit('netns mode: %s (use --modes loopback)' % reason)
            self.hosts = netns.Hosts(('a', 'b', 'c'), label='bench')

    def prefix(self, host):
        if self.hosts:
            return self.hosts.prefix(host)
        return ['env', 'FASTDDS_BUILTIN_TRANSPORTS=UDPv4'] if self.mode == 'loopback-udp' else []

    def start(self, host, factory, *args, **kw):
        p = factory(*args, prefix=self.prefix(host), **kw)
        self.procs.append(p)
        return p

    def close(self):
        for p in reversed(self.procs):
            p.stop(timeout=10)
        if self.hosts:
            self.hosts.close()


def run_case(mode, n, seconds, workdir):
    from fleet_probe import Watched
    from node_process import NodeProcess, wait_until as until
    from trainer_harness import bridge, explorer, trainer, trainer_status, bridge_status
    case_dir = os.path.join(workdir, '%s-%d' % (mode, n))
    os.makedirs(case_dir)
    sources = ['/b%d' % i for i in range(n)]
    place = Placement(mode)
    watch = Watched(os.path.join(case_dir, 'watch'))
    try:
        place.start('c', lambda prefix: NodeProcess(PROBE + ['watch', '--out', watch.out], case_dir, 'probe',
                                                    prefix))
        run_dir = os.path.join(case_dir, 'run')
        t = place.start('c', trainer, case_dir, run_dir, sources=sources, sets=SETS, checkpoint_every=1000,
                        persist_period=0.0, diagnostics_period=1.0)
        latest = os.path.join(run_dir, 'checkpoints', 'latest')
        if not until(lambda: os.path.exists(os.path.join(latest, 'manifest.json')), 180, [t]):
            raise RuntimeError('the trainer wrote no actor; see %s' % t.log_path)
        explorers = []
        for i, s in enumerate(sources):
            host = 'ab'[i % 2]
            place.start(host, bridge, case_dir, ns=s, seed=i, wait_for_consumers=1, diagnostics_period=1.0)
            explorers.append(place.start(host, explorer, case_dir, latest, ns=s, seed=i))
        tr = lambda key, src=None: watch.value(trainer_status(src), key, default=-1)  # noqa: E731
        if not until(lambda: tr('updates') > 200 and all(tr('received', s) > 0 for s in sources), 300, place.procs):
            raise RuntimeError('no steady state in 300 s; logs in %s' % case_dir)
        held = lambda: sum(watch.value(bridge_status(s), 'ack_hold_s', float, 0.0) for s in sources)  # noqa: E731
        r0, u0, c0, t0 = sum(tr('received', s) for s in sources), tr('updates'), cpu_seconds(t.p.pid), time.monotonic()
        h0 = held()
        time.sleep(seconds)
        r1, u1, c1, dt = sum(tr('received', s) for s in sources), tr('updates'), cpu_seconds(t.p.pid), \
            time.monotonic() - t0
        h1 = held()
        per = {s: watch.value(trainer_status(s), 'transitions_per_s', float) for s in sources}
        for e in explorers:
            e.stop()
        time.sleep(3.0)
        lost = {}
        for s in sources:
            published = watch.value(bridge_status(s), 'index', default=-1)
            until(lambda: tr('received', s) >= published, 10)
            lost[s] = published - tr('received', s)
        return {'mode': mode, 'bridges': n, 'seconds': round(dt, 1), 'transitions_per_s': round((r1 - r0) / dt, 1),
                'updates_per_s': round((u1 - u0) / dt, 1), 'trainer_cpu_percent': round(100 * (c1 - c0) / dt, 1),
                'lost': sum(lost.values()), 'per_bridge_per_s_last': per,
                # the share of the window the bridges stood still waiting for the trainer (flow control)
                'bridges_held_percent': round(100 * (h1 - h0) / (n * dt), 1),
                'load_avg_1min': round(os.getloadavg()[0], 2)}
    finally:
        place.close()


def markdown(results, command, when):
    rows = {(r['mode'], r['bridges']): r for r in results}
    seconds = max(r['seconds'] for r in results)
    lines = ['# Fleet throughput: transitions/s into one trainer', '',
             'Measured %s on %s (%d CPUs, shared with other jobs), `%s`. InvertedPendulum-v5, TD3 64-64 batch 128 at '
             'utd 1, lockstep bridges flow-controlled by the trainer; %g s windows after warm-up. netns: trainer on '
             'host c, bridges alternately on hosts a and b (network namespaces on a virtual bridge, UDPv4 only); '
             'loopback: the same processes in one namespace (Fast DDS default transports: shared memory between '
             'processes); loopback-udp: in one namespace, UDPv4 only.' % (
                 when, platform.processor() or platform.machine(), os.cpu_count(), command, seconds), '',
             '| bridges | placement | transitions/s | updates/s | trainer CPU % | bridges held % | lost | load |',
             '|---:|---|---:|---:|---:|---:|---:|---:|']
    for n in sorted({r['bridges'] for r in results}):
        for mode in MODES:
            r = rows.get((mode, n))
            if r:
                lines.append('| %d | %s | %s | %s | %s | %s | %s | %s |' % (
                    n, mode, r['transitions_per_s'], r['updates_per_s'], r['trainer_cpu_percent'],
                    r.get('bridges_held_percent', '-'), r['lost'], r['load_avg_1min']))
    lines += ['', '(bridges held %: the share of the window the bridges stood waiting for the trainer (flow control); '
              'load: the 1-minute load average at the end of the case; other jobs share the machine.)']
    return '\n'.join(lines) + '\n'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bridges', type=int, nargs='+', default=[1, 2, 4, 8])
    ap.add_argument('--modes', nargs='+', default=list(MODES), choices=MODES)
    ap.add_argument('--seconds', type=float, default=20.0, help='measurement window per case')
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--markdown', help='write the table here (the explanation is added by hand)')
    ap.add_argument('--from-json', help='only write --markdown from the results of an earlier --json run')
    args = ap.parse_args()
    if args.from_json:
        with open(args.from_json) as f:
            done = json.load(f)
        with open(args.markdown, 'w') as out:
            out.write(markdown(done['results'], done.get('command', '?'), done.get('date', '?')))
        return
    command = ' '.join(['benchmarks/bench_fleet.py'] + sys.argv[1:])
    isolate_dds()  # loopback cases: LOCALHOST and our own domain; the namespaces get that domain too
    workdir = tempfile.mkdtemp(prefix='bench_fleet_')
    results = []
    for n in args.bridges:
        for mode in args.modes:
            r = run_case(mode, n, args.seconds, workdir)  # a failure leaves workdir (the logs) behind
            print(json.dumps(r), flush=True)
            results.append(r)
    shutil.rmtree(workdir, ignore_errors=True)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'domain': os.environ['ROS_DOMAIN_ID'], 'cpus': os.cpu_count(), 'command': command,
                       'date': time.strftime('%Y-%m-%d'), 'results': results}, f, indent=2)
    if args.markdown:
        with open(args.markdown, 'w') as f:
            f.write(markdown(results, command, time.strftime('%Y-%m-%d')))


if __name__ == '__main__':
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(1))  # finally-blocks tear the fleet down
    main()
