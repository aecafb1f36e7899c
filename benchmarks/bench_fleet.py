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


def run_case(mode, n, seconds, workdir, flood=False):
    from fleet_probe import Watched
    from node_process import NodeProcess, wait_until as until
    from trainer_harness import bridge, explorer, trainer, trainer_status, bridge_status
    case_dir = os.path.join(workdir, '%s-%d%s' % (mode, n, '-flood' if flood else ''))
    os.makedirs(case_dir)
    sources = ['/b%d' % i for i in range(n)]
    place = Placement(mode)
    watch = Watched(os.path.join(case_dir, 'watch'))
    try:
        place.start('c', lambda prefix: NodeProcess(PROBE + ['watch', '--out', watch.out], case_dir, 'probe',
                                                    prefix))
        run_dir = os.path.join(case_dir, 'run')
        t = place.start('c', trainer, case_dir, run_dir, sources=sources, sets=SETS, checkpoint_every=1000,
                        persist_period=0.0, diagnostics_period=1.0, **({'learning_starts': 10 ** 9} if flood else {}))
        latest = os.path.join(run_dir, 'checkpoints', 'latest')
        if not until(lambda: os.path.exists(os.path.join(latest, 'manifest.json')), 180, [t]):
            raise RuntimeError('the trainer wrote no actor; see %s' % t.log_path)
        if flood:
            return flood_case(place, mode, sources, seconds, case_dir, watch, t)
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


def flood_case(place, mode, sources, seconds, case_dir, watch, t):
    """The ingest ceiling without sims: one flooder per host publishes its half of the sources flat out."""
    from node_process import NodeProcess, wait_until as until
    from trainer_harness import trainer_status
    flooders = []
    for k, host in enumerate('ab'):
        mine = sources[k::2]
        if mine:
            out = os.path.join(case_dir, 'sent-%s.json' % host)
            flooders.append((out, len(mine), place.start(host, lambda prefix: NodeProcess(
                PROBE + ['flood', '--sources', *mine, '--seconds', str(seconds), '--out', out], case_dir,
                'flood-' + host, prefix))))
    c0, t0 = cpu_seconds(t.p.pid), time.monotonic()
    until(lambda: all(not p.alive() for _, _, p in flooders), seconds + 90)
    c1, dt = cpu_seconds(t.p.pid), time.monotonic() - t0
    sent = 0
    for out, k, _ in flooders:
        with open(out) as f:
            sent += json.load(f)['sent_per_source'] * k
    received = lambda: sum(watch.value(trainer_status(s), 'received', default=0) for s in sources)  # noqa: E731
    last = -1
    while received() != last:  # until the trainer took in what is still on its way
        last = received()
        time.sleep(3.0)
    got = received()
    return {'mode': mode, 'bridges': len(sources), 'flood': True, 'seconds': seconds, 'offered_per_s': round(
        sent / seconds, 1), 'transitions_per_s': round(got / seconds, 1), 'lost': sent - got, 'updates_per_s': 0.0,
        'trainer_cpu_percent': round(100 * (c1 - c0) / dt, 1), 'load_avg_1min': round(os.getloadavg()[0], 2)}


def markdown(results, command, when):
    loops = {(r['mode'], r['bridges']): r for r in results if not r.get('flood')}
    floods = {(r['mode'], r['bridges']): r for r in results if r.get('flood')}
    seconds = max(r['seconds'] for r in results)
    lines = ['# Fleet throughput: transitions/s into one trainer', '',
             'Measured %s on %s (%d CPUs, shared with other jobs), `%s`. InvertedPendulum-v5, TD3 64-64 batch 128 at '
             'utd 1, lockstep bridges flow-controlled by the trainer; %g s windows after warm-up. netns: trainer on '
             'host c, bridges alternately on hosts a and b (network namespaces on a virtual bridge, UDPv4 only); '
             'loopback: the same processes in one namespace (Fast DDS default transports: shared memory between '
             'processes); loopback-udp: in one namespace, UDPv4 only.' % (
                 when, platform.processor() or platform.machine(), os.cpu_count(), command, seconds), '']
    if loops:
        lines += ['| bridges | placement | transitions/s | updates/s | trainer CPU % | bridges held % | lost | load |',
                  '|---:|---|---:|---:|---:|---:|---:|---:|']
        for n, mode in sorted({(n, m) for m, n in loops}, key=lambda k: (k[0], MODES.index(k[1]))):
            r = loops[mode, n]
            lines.append('| %d | %s | %s | %s | %s | %s | %s | %s |' % (
                n, mode, r['transitions_per_s'], r['updates_per_s'], r['trainer_cpu_percent'],
                r.get('bridges_held_percent', '-'), r['lost'], r['load_avg_1min']))
        lines += ['', '(bridges held %: the share of the window the bridges stood waiting for the trainer (flow '
                  'control); load: the 1-minute load average at the end of the case; other jobs share the machine.)']
    if floods:
        lines += ['', 'Ingest ceiling (`--flood`: no sims, no learning; one publisher process per host sends '
                  'pre-packed transitions flat out, without flow control):', '',
                  '| topics | placement | offered/s | received/s | lost | trainer CPU % | load |',
                  '|---:|---|---:|---:|---:|---:|---:|']
        for n, mode in sorted({(n, m) for m, n in floods}, key=lambda k: (k[0], MODES.index(k[1]))):
            r = floods[mode, n]
            lines.append('| %d | %s | %s | %s | %s | %s | %s |' % (
                n, mode, r['offered_per_s'], r['transitions_per_s'], r['lost'], r['trainer_cpu_percent'],
                r['load_avg_1min']))
    return '\n'.join(lines) + '\n'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bridges', type=int, nargs='+', default=[1, 2, 4, 8])
    ap.add_argument('--modes', nargs='+', default=list(MODES), choices=MODES)
    ap.add_argument('--seconds', type=float, default=20.0, help='measurement window per case')
    ap.add_argument('--flood', action='store_true', help='synthetic publishers instead of bridge+explorer loops, '
                    'no learning: the ingest ceiling of each placement')
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--markdown', help='write the table here (the explanation is added by hand)')
    ap.add_argument('--from-json', nargs='+', help='only write --markdown from earlier --json runs')
    args = ap.parse_args()
    if args.from_json:
        results, runs = [], []
        for path in args.from_json:
            with open(path) as f:
                done = json.load(f)
            results += done['results']
            runs.append('`%s` (%s)' % (done.get('command', '?'), done.get('date', '?')))
        with open(args.markdown, 'w') as out:
            out.write(markdown(results, '` and `'.join(r.split('` (')[0].strip('`') for r in runs),
                               runs[0].rsplit('(', 1)[1].rstrip(')')))
        return
    command = ' '.join(['benchmarks/bench_fleet.py'] + sys.argv[1:])
    isolate_dds()  # loopback cases: LOCALHOST and our own domain; the namespaces get that domain too
    workdir = tempfile.mkdtemp(prefix='bench_fleet_')
    results = []
    for n in args.bridges:
        for mode in args.modes:
            r = run_case(mode, n, args.seconds, workdir, args.flood)  # a failure leaves workdir (its logs)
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
