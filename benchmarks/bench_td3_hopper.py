"""SB3 TD3 vs detctl's TD3 on Hopper-v5, side by side in one invocation.

Identical settings for every run: 400-300 actor and critics, batch 256, one update per env step, lr 3e-4,
tau 0.005, gamma 0.99, Gaussian exploration sigma 0.1, policy delay 2, target smoothing 0.2 / clip 0.5, twin
critics, the same torch thread count, the same number of env steps. `learning_starts` is small so updates
dominate. Each run is its own subprocess (peak RSS is its own) and reports, separately:

  startup   process start -> first env step (imports, env and network construction)
  warm-up   the first `--warmup` steps after learning starts (first-call costs, any compilation)
  steady    the next `--steps` steps: env steps/s (wall), steps per CPU-second, updates/s
  update    update-only rate on a sampled batch (no env), against the ceiling below

Ceiling: FLOPs of one TD3 update (counted below: the products the update needs) / matmul throughput
measured in the same invocation and thread count, fp32 and bf16, at the update's dominant shape
(256x400 @ 400x300) and at 2048^3 (peak).

Ours runs with fast_path=off (the plain autograd update), fp32 (fused, fp32) and auto (what the CLI picks:
bf16 on CPUs with AMX or AVX512-BF16). Needs:  .venv/bin/pip install --no-deps -r requirements-bench.txt
Run:  .venv/bin/python benchmarks/bench_td3_hopper.py --threads 1 2 [--steps 3000] [--warmup 300]
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

T_PROCESS = time.perf_counter()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

ENV_ID = 'Hopper-v5'
OBS, ACT, HIDDEN, BATCH = 11, 3, (400, 300), 256
IMPLS = {'sb3': 'SB3 TD3', 'off': 'ours, plain fp32', 'fp32': 'ours, fast fp32', 'auto': 'ours, fast (auto)'}


def update_flops(obs=OBS, act=ACT, hidden=HIDDEN, batch=BATCH, policy_delay=2, critics=2):
    """Multiply-adds x2 of one TD3 update: target actor + target critics forward; each critic forward,
    weight grads and input grads of its hidden layers; every `policy_delay` updates actor forward, Q1
    forward, Q1 input grads (all layers), actor weight grads and hidden input grads."""
    def layers(sizes):
        return [(a, b) for a, b in zip(sizes[:-1], sizes[1:])]
    actor = layers([obs, *hidden, act])
    critic = layers([obs + act, *hidden, 1])
    fwd = lambda ls: sum(2 * a * b for a, b in ls)
    dx_hidden = lambda ls: sum(2 * a * b for a, b in ls[1:])
    target = fwd(actor) + critics * fwd(critic)
    critic_step = critics * (2 * fwd(critic) + dx_hidden(critic))
    actor_step = fwd(actor) + 2 * fwd(critic) + fwd(actor) + dx_hidden(actor)
    return batch * (target + critic_step + actor_step / policy_delay)


def _peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Clock:
    """Wall and CPU time at the marks: learning start, end of warm-up, end of the measured window."""

    def __init__(self, learning_starts, warmup, steps):
        self.marks = {learning_starts: 'learn', learning_starts + warmup: 'warm',
                      learning_starts + warmup + steps: 'end'}
        self.t = {}
        self.first = None

    def __call__(self, step, updates):
        if self.first is None:
            self.first = time.perf_counter()
        name = self.marks.get(step)
        if name:
            self.t[name] = (time.perf_counter(), time.process_time(), updates)

    def report(self, args):
        (tw, cw, uw), (te, ce, ue) = self.t['warm'], self.t['end']
        tl = self.t['learn'][0]
        return {'startup_s': self.first - T_PROCESS, 'warmup_s': tw - tl, 'steady_steps_per_s': args.steps / (te - tw),
                'steady_steps_per_cpu_s': args.steps / (ce - cw), 'steady_updates_per_s': (ue - uw) / (te - tw)}


def _time_updates(fn, n):
    fn()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t), n / (time.process_time() - c)


def child_sb3(args):
    import numpy as np
    import torch
    torch.set_num_threads(args.threads)
    import gymnasium as gym
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    clock = Clock(args.learning_starts, args.warmup, args.steps)

    class Marks(BaseCallback):
        def _on_step(self):
            clock(self.num_timesteps, self.model._n_updates)
            return True

    env = gym.make(ENV_ID)
    model = TD3('MlpPolicy', env, learning_rate=3e-4, buffer_size=args.total, learning_starts=args.learning_starts,
                batch_size=BATCH, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                action_noise=NormalActionNoise(np.zeros(ACT), 0.1 * np.ones(ACT)), policy_delay=2,
                target_policy_noise=0.2, target_noise_clip=0.5, policy_kwargs={'net_arch': list(HIDDEN)},
                seed=0, device='cpu', verbose=0)
    model.learn(total_timesteps=args.total, callback=Marks())
    out = clock.report(args)
    out['update_only_per_s'], out['update_only_per_cpu_s'] = _time_updates(
        lambda: model.train(gradient_steps=1, batch_size=BATCH), args.update_reps)
    return out


def child_ours(args, fast_path):
    import torch
    torch.set_num_threads(args.threads)
    from policies import ddpg
    from policies.config import load_config
    clock = Clock(args.learning_starts, args.warmup, args.steps)
    sets = ['learning_starts=%d' % args.learning_starts, 'batch_size=%d' % BATCH, 'hidden=[400,300]',
            'actor_lr=3.0e-4', 'critic_lr=3.0e-4', 'tau=0.005', 'gamma=0.99', 'noise_start=0.1', 'noise_end=0.1',
            'target_sync=soft', 'twin_critics=true', 'target_smoothing=true', 'smoothing_noise=0.2',
            'smoothing_clip=0.5', 'policy_delay=2', 'train_every=1', 'gradient_steps=1',
            'eval_every=%d' % (10 * args.total), 'eval_episodes=1', 'checkpoint_every=%d' % (10 * args.total),
            'save_replay=false', 'tensorboard=false', 'threads=%d' % args.threads, 'fast_path=%s' % fast_path,
            'buffer_size=%d' % args.total]
    cfg = load_config('td3', ENV_ID, None, sets)
    seen = {}

    def on_step(step, agent):
        seen['agent'] = agent
        clock(step, agent.critic_updates)

    with tempfile.TemporaryDirectory() as d:
        cfg.update(run_dir=d, resume=None, command='bench', progress=False, total_steps=args.total, seed=0)
        ddpg.train(cfg, on_step=on_step)
    out = clock.report(args)
    agent = seen['agent']
    out['resolved_fast_path'] = agent.fast_path
    g = torch.Generator().manual_seed(0)
    batch = {'obs': torch.randn(BATCH, OBS, generator=g), 'act': torch.rand(BATCH, ACT, generator=g) * 2 - 1,
             'rew': torch.randn(BATCH, generator=g), 'next_obs': torch.randn(BATCH, OBS, generator=g),
             'done': torch.zeros(BATCH)}
    out['update_only_per_s'], out['update_only_per_cpu_s'] = _time_updates(lambda: agent.update(batch),
                                                                            args.update_reps)
    return out


def child_ceiling(args):
    import torch
    from policies.cpu import cpu_has_fast_bf16
    torch.set_num_threads(args.threads)
    out = {}
    for name, dtype in (('fp32', torch.float32), ('bf16', torch.bfloat16)):
        for label, (m, k, n), max_reps in (('shape', (BATCH, HIDDEN[0], HIDDEN[1]), 400),
                                           ('peak', (2048, 2048, 2048), 8)):
            if name == 'bf16' and label == 'peak' and not cpu_has_fast_bf16():
                # Emulated bf16: a 2048^3 product took ~1 min on an AMD Zen 3 core (AVX2). Not a ceiling.
                out['bf16_peak_gflops'] = out['bf16_peak_cpu_gflops'] = None
                continue
            a, b = torch.randn(m, k).to(dtype), torch.randn(k, n).to(dtype)
            torch.mm(a, b)   # first call: library set-up, not timed
            t = time.perf_counter()
            torch.mm(a, b)
            # Batches of at most ~0.3 s, so a slow dtype (emulated bf16 at the update's shape) stays quick.
            reps = max(1, min(max_reps, int(0.3 / max(time.perf_counter() - t, 1e-9))))
            best, best_cpu = float('inf'), float('inf')
            for _ in range(5):   # best of 5 batches: the least-disturbed estimate on a shared machine
                torch.mm(a, b)
                t, c = time.perf_counter(), time.process_time()
                for _ in range(reps):
                    torch.mm(a, b)
                best = min(best, (time.perf_counter() - t) / reps)
                best_cpu = min(best_cpu, (time.process_time() - c) / reps / args.threads)
            out['%s_%s_gflops' % (name, label)] = 2 * m * k * n / best / 1e9
            # per CPU-second of each of the `threads` threads: what the cores deliver when we get them
            out['%s_%s_cpu_gflops' % (name, label)] = 2 * m * k * n / best_cpu / 1e9
    return out


def child(args):
    if args.child == 'ceiling':
        out = child_ceiling(args)
    elif args.child == 'sb3':
        out = child_sb3(args)
    else:
        out = child_ours(args, args.child)
    out['peak_rss_mib'] = _peak_rss_mib()
    print('RESULT ' + json.dumps(out), flush=True)


def run_child(args, name, threads):
    cmd = [sys.executable, os.path.abspath(__file__), '--child', name, '--threads', str(threads),
           '--steps', str(args.steps), '--warmup', str(args.warmup), '--learning-starts', str(args.learning_starts),
           '--update-reps', str(args.update_reps)]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONPATH=ROOT)
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    for line in p.stdout.splitlines():
        if line.startswith('RESULT '):
            return json.loads(line[len('RESULT '):])
    raise SystemExit('%s (threads=%d) failed:\n%s\n%s' % (name, threads, p.stdout[-2000:], p.stderr[-4000:]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--steps', type=int, default=3000, help='measured env steps (after learning starts + warm-up)')
    ap.add_argument('--warmup', type=int, default=300, help='update steps excluded from the steady state')
    ap.add_argument('--learning-starts', type=int, default=1000)
    ap.add_argument('--update-reps', type=int, default=300, help='updates timed without the env')
    ap.add_argument('--impls', default='sb3,off,fp32,auto', help='comma list of ' + ','.join(IMPLS))
    ap.add_argument('--json', help='also write all numbers here')
    ap.add_argument('--child', help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.total = args.learning_starts + args.warmup + args.steps
    if args.child:
        args.threads = args.threads[0]
        return child(args)
    from detctl_ros.ros_env import isolate_dds
    isolate_dds()   # nothing here speaks DDS, but children inherit a loopback-only, private domain anyway

    flops = update_flops()
    impls = args.impls.split(',')
    everything = {'flops_per_update': flops, 'args': vars(args), 'runs': {}}
    print('TD3 %s, 400-300, batch %d, 1 update/step, learning_starts %d, warm-up %d, measured %d steps; '
          '%.3f GFLOP/update' % (ENV_ID, BATCH, args.learning_starts, args.warmup, args.steps, flops / 1e9))
    print('load average at start: %s' % ' '.join('%.1f' % x for x in os.getloadavg()))
    for threads in args.threads:
        ceil = run_child(args, 'ceiling', threads)
        runs = {name: run_child(args, name, threads) for name in impls}
        everything['runs'][threads] = {'ceiling': ceil, **runs}
        # updates/s each throughput allows (None: not measured)
        c = {k[:-len('_gflops')]: (v * 1e9 / flops if v is not None else None) for k, v in ceil.items()}
        # The ceiling is the faster dtype's: bf16 on CPUs with hardware bf16, fp32 where it is emulated.
        best = 'bf16' if c['bf16_shape_cpu'] >= c['fp32_shape_cpu'] else 'fp32'
        num = lambda x: 'n/a' if x is None else '%.0f' % x
        print('\n== %d thread(s) ==' % threads)
        print('matmul GFLOP/s (wall | per CPU-s x threads), 256x400@400x300: fp32 %s | %s, bf16 %s | %s;'
              '  2048^3: fp32 %s | %s, bf16 %s | %s' % tuple(
                  num(ceil['%s_%s%s_gflops' % (d, s_, w)]) for s_ in ('shape', 'peak') for d in ('fp32', 'bf16')
                  for w in ('', '_cpu')))
        print('ceiling updates/s at the update shape (wall | CPU): fp32 %s | %s, bf16 %s | %s;  at 2048^3 '
              'bf16 %s | %s; %%ceil is of the %s ceiling' % (
                  num(c['fp32_shape']), num(c['fp32_shape_cpu']), num(c['bf16_shape']), num(c['bf16_shape_cpu']),
                  num(c['bf16_peak']), num(c['bf16_peak_cpu']), best))
        hdr = ('run', 'steps/s', 'xSB3', 'st/cpu-s', 'xSB3', 'upd/s', 'xSB3', 'upd/cpu-s', '%ceil', 'startup',
               'warm-up', 'RSS MiB')
        print('%-26s %8s %6s %8s %6s %7s %6s %9s %9s %8s %8s %8s' % hdr)
        base = runs.get('sb3')
        for name in impls:
            r = runs[name]
            label = IMPLS[name] + (' [%s]' % r['resolved_fast_path'] if name == 'auto' else '')
            ratio = lambda key: (r[key] / base[key]) if base else float('nan')
            # % of the ceiling: update-only rate per thread-CPU-second vs the ceiling per thread-CPU-second,
            # both measured on the same cores in this invocation (robust to other load on the machine)
            pct = 100 * r['update_only_per_cpu_s'] * threads / c[best + '_shape_cpu']
            print('%-26s %8.1f %5.2fx %8.1f %5.2fx %7.1f %5.2fx %9.1f %8.0f%% %7.1fs %7.1fs %8.0f' % (
                label, r['steady_steps_per_s'], ratio('steady_steps_per_s'), r['steady_steps_per_cpu_s'],
                ratio('steady_steps_per_cpu_s'), r['update_only_per_s'], ratio('update_only_per_s'),
                r['update_only_per_cpu_s'], pct, r['startup_s'], r['warmup_s'], r['peak_rss_mib']))
        print('load average now: %s' % ' '.join('%.1f' % x for x in os.getloadavg()))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(everything, f, indent=1)


if __name__ == '__main__':
    main()
