"""A3C throughput with 1, 2, ... workers: env steps/s, shared updates/s, scaling efficiency.

Each worker count runs `policies.a3c.train` in its own subprocess (so peak RSS is its own: the main process
and, separately, the largest worker) for `--steps` env steps summed over workers, with the env's own A3C
config (policies/configs/a3c/<env>.yaml: Hopper-v5 = Gaussian MLP, 20-step rollouts, Adam; Atari = the
A3C paper's conv net, 5-step rollouts, shared RMSProp). Rates are measured inside the run, between the first
and the last progress report of the main process, so process start and the final evaluation are excluded.

Scaling: efficiency(w) = rate(w) / (w * rate(1)). A3C workers share nothing but the parameters and the
optimiser statistics (lock-free, Hogwild-style), so on c free cores the rate should grow ~linearly while
w <= c; with w > c the workers time-share the cores. Run it with the machine otherwise idle.

    .venv/bin/python benchmarks/bench_a3c.py [--env Hopper-v5] [--workers 1 2 4] [--steps 40000]
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def child(args):
    from policies import a3c
    from policies.config import load_config
    from policies import logger as logger_mod
    marks = []   # (time, global step, shared updates) as the main process sees them
    original = logger_mod.RunLogger.progress

    def progress(self, step, updates):
        if not marks or step != marks[-1][1]:
            marks.append((time.perf_counter(), step, updates))
        return original(self, step, updates)

    logger_mod.RunLogger.progress = progress
    cfg = load_config('a3c', args.env, None, ['workers=%d' % args.child_workers, 'total_steps=%d' % args.steps,
                                                'eval_every=0', 'eval_episodes=1', 'tensorboard=false',
                                                'checkpoint_every=%d' % (10 * args.steps)])
    with tempfile.TemporaryDirectory() as d:
        cfg.update(run_dir=d, resume=None, command='bench', progress=False, seed=0)
        a3c.train(cfg)
    # skip the first 10 % of the steps (workers starting, first-call costs)
    start = next(m for m in marks if m[1] >= args.steps // 10)
    end = marks[-1]
    return {'steps_per_s': (end[1] - start[1]) / (end[0] - start[0]),
            'updates_per_s': (end[2] - start[2]) / (end[0] - start[0]),
            'peak_rss_main_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            'peak_rss_worker_mib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--env', default='Hopper-v5')
    ap.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--steps', type=int, default=40000, help='env steps per run, summed over workers')
    ap.add_argument('--json', help='also write the results here')
    ap.add_argument('--child-workers', type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_workers:
        print('RESULT ' + json.dumps(child(args)), flush=True)
        return
    print('A3C %s, %d env steps per run (first 10 %% not timed), cores: %d, load average at start: %s' % (
        args.env, args.steps, os.cpu_count(), ' '.join('%.1f' % x for x in os.getloadavg())))
    rows = {}
    for w in args.workers:
        cmd = [sys.executable, os.path.abspath(__file__), '--env', args.env, '--steps', str(args.steps),
               '--child-workers', str(w)]
        env = dict(os.environ, OMP_NUM_THREADS='1', MKL_NUM_THREADS='1', PYTHONPATH=ROOT)
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        res = [line for line in p.stdout.splitlines() if line.startswith('RESULT ')]
        if p.returncode != 0 or not res:
            raise SystemExit('workers=%d failed:\n%s\n%s' % (w, p.stdout[-2000:], p.stderr[-4000:]))
        rows[w] = json.loads(res[-1][len('RESULT '):])
    base = rows[args.workers[0]]['steps_per_s'] / args.workers[0]
    print('%-8s %10s %10s %12s %11s %13s %15s' % ('workers', 'steps/s', 'updates/s', 'per worker', 'efficiency',
                                               'RSS main MiB', 'RSS worker MiB'))
    for w, r in rows.items():
        print('%-8d %10.0f %10.0f %12.0f %10.0f%% %13.0f %15.0f' % (
            w, r['steps_per_s'], r['updates_per_s'], r['steps_per_s'] / w, 100 * r['steps_per_s'] / (w * base),
            r['peak_rss_main_mib'], r['peak_rss_worker_mib']))
    print('load average now: %s' % ' '.join('%.1f' % x for x in os.getloadavg()))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'env': args.env, 'steps': args.steps, 'runs': rows}, f, indent=1)


if __name__ == '__main__':
    main()
