"""Soak: policy_node + sim_bridge in lockstep for N control steps -- memory growth, latency drift, counters.

    nice -n 10 .venv/bin/python benchmarks/soak.py --steps 1000000 --markdown results/fleet/soak.md

Both are the real executables over DDS on loopback (this process reserves its own ROS_DOMAIN_ID). Every
--sample-every steps (read from the bridge's /diagnostics) it records the resident set size of both
processes (/proc/<pid>/status VmRSS), the bridge's step count and policy_node's latency p99 (state in ->
command out, over its last 4096 commands). At the end it pauses the bridge and checks the counters: every
command policy_node sent was received by the bridge, and every command the bridge received was applied
(a step, or the answer to a terminal / reset state), refused (counted by reason) or is the one held
by the pause. Reported:
- RSS growth per 10^5 steps: least-squares slope over the run after the first 10 % (start-up allocations,
  caches warming) for each process; the goal is < 1 MB;
- latency p99 and the loop rate (steps/s) in the first vs the last 10 % of the steps;
- the counter equation and whether it holds.
The actor is an untrained InvertedPendulum actor by default (episodes of a few steps: the soak exercises
resets as much as steps); --checkpoint serves another.

--mode realtime runs the bridge on the wall clock for --minutes instead (wait_for_commander on) and adds the
real-time factor, period overruns and dropped steps in the first vs the last 10 % to the report; its counter
check is that every command sent arrived (in realtime the bridge holds the newest command, so a command is
applied for as many steps as it stays the newest, or superseded unapplied):

    nice -n 10 .venv/bin/python benchmarks/soak.py --mode realtime --minutes 30 \\
        --checkpoint results/actors/Hopper-v5 --env Hopper-v5 --markdown results/fleet/soak_realtime.md
"""
import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from detctl_ros.ros_env import isolate_dds  # noqa: E402
from bench_trainer_ingest import rss_mb, start as start_exe, stop  # noqa: E402
from sim_bridge.bridge import REJECT_REASONS as REFUSALS  # noqa: E402

ENV_ID = 'InvertedPendulum-v5'
# realtime: the bridge's figures sampled beside RSS and latency (/diagnostics keys)
REALTIME_KEYS = ('realtime_factor', 'period_overruns', 'steps_dropped', 'tick_late_max_ms')


def start(exe, params, log):
    return start_exe([exe, '--ros-args'] + [x for k, v in params.items() for x in ('-p', '%s:=%s' % (k, v))], log)


def slope_per_1e5(steps, values):
    s, v = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    if len(s) < 3 or s[-1] == s[0]:
        return float('nan')
    return float(np.polyfit(s, v, 1)[0] * 1e5)


class Observer:
    """This process's rclpy node: the newest /diagnostics values of the bridge and the policy."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger
        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('soak_observer')
        self.values, self.fresh = {}, set()
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 50)
        self.pause = self.node.create_client(Trigger, '/pause')
        self.Trigger = Trigger

    def _on(self, msg):
        for st in msg.status:
            self.values[st.name] = {kv.key: kv.value for kv in st.values}
            self.fresh.add(st.name)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def get(self, name, key, cast=int, default=None):
        try:
            return cast(self.values[name][key])
        except (KeyError, ValueError):
            return default

    def call_pause(self):
        if not self.pause.wait_for_service(timeout_sec=5.0):
            return False
        fut = self.pause.call_async(self.Trigger.Request())
        end = time.monotonic() + 5.0
        while not fut.done() and time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        return fut.done() and fut.result().success

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown()


def untrained_actor(path):
    from policies.config import load_config
    from policies.online import OnlineLearner
    return OnlineLearner(load_config('td3', ENV_ID, sets=['hidden=[64,64]'])).save_actor(path)


def soak(args, workdir):
    ckpt = args.checkpoint or untrained_actor(os.path.join(workdir, 'actor'))
    log = open(os.path.join(workdir, 'soak.log'), 'w')
    obs = Observer()
    policy = start('policy_node', {'checkpoint': ckpt, 'diagnostics_period': 1.0}, log)
    bridge = start('sim_bridge', {'env': args.env, 'seed': 0, 'mode': args.mode, 'diagnostics_period': 1.0,
                                  'publish_clock': 'false'}, log)
    realtime = args.mode == 'realtime'
    b_name, p_name = '/sim_bridge', '/policy_node: policy'
    samples = []
    t_start, t_first = time.monotonic(), 0.0
    try:
        next_sample = 0
        while True:
            obs.spin(0.5)
            for p in (policy, bridge):
                if p.poll() is not None:
                    raise RuntimeError('a node exited (%s); see %s' % (p.returncode, log.name))
            if b_name not in obs.fresh or p_name not in obs.fresh:
                continue
            obs.fresh.clear()
            steps = obs.get(b_name, 'steps', default=0)
            if steps and not t_first:
                t_first = time.monotonic()
            done = (time.monotonic() - t_first >= 60 * args.minutes) if realtime and t_first else steps >= args.steps
            if steps and (steps >= next_sample or done):  # from the first step on, and the end
                samples.append({'t': round(time.monotonic() - t_start, 2), 'steps': steps,
                                'rss_bridge_mb': rss_mb(bridge.pid), 'rss_policy_mb': rss_mb(policy.pid),
                                'latency_p99_us': obs.get(p_name, 'latency_p99_us', float),
                                'latency_p50_us': obs.get(p_name, 'latency_p50_us', float),
                                'episodes': obs.get(b_name, 'episode', default=0)})
                if realtime:
                    samples[-1].update({k: obs.get(b_name, k, float) for k in REALTIME_KEYS})
                next_sample = steps + args.sample_every
                if args.verbose:
                    print(json.dumps(samples[-1]), flush=True)
            if done:
                break
        assert obs.call_pause(), 'the bridge did not answer its pause service'
        obs.fresh.clear()
        obs.spin(3.0)  # a diagnostics round of both after the pause
        counters = {k: obs.get(b_name, k, default=0) for k in
                    ('steps', 'commands_received', 'terminal_answers', 'discarded_answers', 'stop_commands',
                     'lockstep_timeouts', 'republished', 'commands_superseded', *REFUSALS)}
        # what policy_node sent: one answer per state, plus the answers it sent again (a state republished)
        counters['policy_commands'] = obs.get(p_name, 'commands', default=-1) + obs.get(p_name, 'resends', default=0)
        counters['held'] = 1 if obs.get(b_name, 'paused', default=0) else 0
        # realtime: no state comes while paused, so policy_node's watchdog trips and sends its zero-effort stop
        counters['policy_watchdog_stops'] = obs.get(p_name, 'watchdog_trips', default=0)
    finally:
        for p in (policy, bridge):
            stop(p)
        obs.close()
        log.close()
    return ckpt, samples, counters, time.monotonic() - t_start


def summarise(samples, counters, args):
    steps = [s['steps'] for s in samples]
    total = steps[-1]
    tail = [s for s in samples if s['steps'] >= 0.1 * total]
    # the samples spanning the first / last 10 % of the steps (with the neighbour just outside, for a rate)
    n_first = max(2, sum(1 for s in samples if s['steps'] <= 0.1 * total) + 1)
    n_last = max(2, sum(1 for s in samples if s['steps'] >= 0.9 * total) + 1)
    first, last = samples[:n_first], samples[-n_last:]

    def rate(part):
        return (part[-1]['steps'] - part[0]['steps']) / max(1e-9, part[-1]['t'] - part[0]['t']) if len(part) > 1 \
            else float('nan')
    refused = sum(counters[k] for k in REFUSALS)
    applied = counters['steps'] + counters['terminal_answers'] + counters['discarded_answers']
    growth = lambda key: round(slope_per_1e5([s['steps'] for s in tail], [s[key] for s in tail]), 3)  # noqa: E731
    out = {
        'steps': total, 'episodes': samples[-1]['episodes'], 'wall_s': samples[-1]['t'],
        'rss_bridge_mb_first_last': [round(tail[0]['rss_bridge_mb'], 1), round(samples[-1]['rss_bridge_mb'], 1)],
        'rss_policy_mb_first_last': [round(tail[0]['rss_policy_mb'], 1), round(samples[-1]['rss_policy_mb'], 1)],
        'rss_bridge_growth_mb_per_1e5': growth('rss_bridge_mb'),
        'rss_policy_growth_mb_per_1e5': growth('rss_policy_mb'),
        # the median of policy_node's p99 (each over its last 4096 commands) at the samples of that part
        'latency_p99_us_first_last': [round(float(np.nanmedian([s['latency_p99_us'] for s in part])), 1)
                                      for part in (first, last)],
        'latency_p50_us_first_last': [round(float(np.nanmedian([s['latency_p50_us'] for s in part])), 1)
                                      for part in (first, last)],
        'steps_per_s_first_last': [round(rate(first), 1), round(rate(last), 1)],
        'rss_bridge_growth_mb_per_hour': round(_per_hour(tail, 'rss_bridge_mb'), 3),
        'rss_policy_growth_mb_per_hour': round(_per_hour(tail, 'rss_policy_mb'), 3),
        'counters': counters,
        # every command sent arrived; every command received was applied, refused, a stop, or is held by the pause
        'commands_sent_equals_received': counters['policy_commands'] + (
            counters['policy_watchdog_stops'] if args.mode == 'realtime' else 0) == counters['commands_received'],
        'received_equals_applied_refused_held': None if args.mode == 'realtime' else counters['commands_received']
        == applied + refused + counters['stop_commands'] + counters['held'],
    }
    if args.mode == 'realtime':
        out['realtime_factor_first_last'] = [round(float(np.nanmedian([x['realtime_factor'] for x in part])), 3)
                                             for part in (first, last)]
        # overruns and dropped steps within each part (counters: last minus first sample of the part)
        for key in ('period_overruns', 'steps_dropped'):
            out[key + '_first_last'] = [int(part[-1][key] - part[0][key]) for part in (first, last)]
        out['tick_late_max_ms_first_last'] = [round(max(x['tick_late_max_ms'] for x in part), 1)
                                              for part in (first, last)]
    return out


def _per_hour(samples, key):
    t, v = np.asarray([s['t'] for s in samples], float), np.asarray([s[key] for s in samples], float)
    return float(np.polyfit(t, v, 1)[0] * 3600) if len(t) > 2 and t[-1] > t[0] else float('nan')


def counter_line(s, c, mode):
    equal = 'equal' if s['commands_sent_equals_received'] else 'NOT equal'
    refused = '%d (%s)' % (sum(c[k] for k in REFUSALS), ', '.join('%s %d' % (k, c[k]) for k in REFUSALS if c[k])
                           or 'none')
    if mode == 'realtime':
        return ('Counters after pausing the bridge: policy_node sent %d commands and %d watchdog stops, the bridge '
                'received %d (%s); it stepped %d times and refused %s.' % (
                    c['policy_commands'], c['policy_watchdog_stops'], c['commands_received'], equal, c['steps'],
                    refused))
    return ('Counters after pausing the bridge: policy_node sent %d commands, the bridge received %d (%s); the '
            'bridge applied %d as steps, %d as answers to terminal states and %d to reset states, refused %s, took '
            '%d stop commands and holds %d for the pause: %s.' % (
                c['policy_commands'], c['commands_received'], equal, c['steps'], c['terminal_answers'],
                c['discarded_answers'], refused, c['stop_commands'], c['held'],
                'consistent' if s['received_equals_applied_refused_held'] else 'NOT consistent'))


def markdown(s, args, wall):
    c = s['counters']
    realtime = []
    if args.mode == 'realtime':
        realtime = [
            '| real-time factor (median of the samples) | %.3f | %.3f |' % tuple(s['realtime_factor_first_last']),
            '| period overruns | %d | %d |' % tuple(s['period_overruns_first_last']),
            '| steps dropped (stalls beyond the catch-up) | %d | %d |' % tuple(s['steps_dropped_first_last']),
            '| tick lateness max (ms) | %.1f | %.1f |' % tuple(s['tick_late_max_ms_first_last'])]
    return '\n'.join([
        '# Soak: policy_node + sim_bridge in %s' % args.mode, '',
        'Measured %s on %s (%d CPUs, 1-minute load average %.1f at the end): `%s`, %s, %d control steps '
        '(%d episodes) in %.0f s.' % (time.strftime('%Y-%m-%d'), platform.processor() or platform.machine(),
                                     os.cpu_count(), os.getloadavg()[0],
                                     ' '.join(['benchmarks/soak.py'] + sys.argv[1:]), args.env, s['steps'],
                                     s['episodes'], wall), '',
        '| measure | sim_bridge | policy_node | goal |', '|---|---:|---:|---|',
        '| RSS after the first 10 %% -> end (MB) | %.1f -> %.1f | %.1f -> %.1f | |' % (
            *s['rss_bridge_mb_first_last'], *s['rss_policy_mb_first_last']),
        '| RSS growth per 10^5 steps (MB, least squares after the first 10 %%) | %.3f | %.3f | < 1 |' % (
            s['rss_bridge_growth_mb_per_1e5'], s['rss_policy_growth_mb_per_1e5']),
        '| RSS growth per hour (MB, the same fit over wall time) | %.3f | %.3f | |' % (
            s['rss_bridge_growth_mb_per_hour'], s['rss_policy_growth_mb_per_hour']), '',
        '| measure | first 10 % | last 10 % |', '|---|---:|---:|',
        '| policy_node latency p99 (state in -> command out, us) | %.1f | %.1f |' % tuple(
            s['latency_p99_us_first_last']),
        '| policy_node latency p50 (us) | %.1f | %.1f |' % tuple(s['latency_p50_us_first_last']),
        '| loop rate (steps/s) | %.1f | %.1f |' % tuple(s['steps_per_s_first_last']), *realtime, '',
        counter_line(s, c, args.mode), '',
        'Lockstep timeouts: %d; states republished while waiting: %d.' % (c['lockstep_timeouts'], c['republished'])
        if args.mode == 'lockstep' else 'Realtime: %d commands superseded by a newer one before a step applied them.'
        % c['commands_superseded'],
        ''])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--steps', type=int, default=1_000_000, help='lockstep: control steps to run')
    ap.add_argument('--minutes', type=float, default=30.0, help='realtime: wall-clock minutes to run')
    ap.add_argument('--env', default=ENV_ID)
    ap.add_argument('--checkpoint', help='actor to serve (default: an untrained one for --env)')
    ap.add_argument('--sample-every', type=int, default=5000, help='steps between samples')
    ap.add_argument('--json', help='write samples and summary here')
    ap.add_argument('--markdown', help='write the tables here')
    ap.add_argument('--verbose', action='store_true')
    args = ap.parse_args()
    if args.checkpoint is None and args.env != ENV_ID:
        ap.error('--checkpoint is needed for %s' % args.env)
    isolate_dds()
    workdir = tempfile.mkdtemp(prefix='soak_')
    ckpt, samples, counters, wall = soak(args, workdir)
    summary = summarise(samples, counters, args)
    print(json.dumps(summary, indent=1), flush=True)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'summary': summary, 'samples': samples, 'checkpoint': ckpt}, f, indent=1)
    if args.markdown:
        with open(args.markdown, 'w') as f:
            f.write(markdown(summary, args, wall))


if __name__ == '__main__':
    main()
