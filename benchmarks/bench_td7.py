"""The reference TD7 (sfujim/TD7) vs detctl's TD7 on Hopper-v5, side by side in one invocation.

The reference is not vendored: pass the path of a checkout of https://github.com/sfujim/TD7 (its TD7.py and
buffer.py are imported from there and driven on Gymnasium by a small adapter below). Both run TD7's published
hyper-parameters (256-wide networks, batch 256, zs_dim 256, LAP, value clipping, target refresh every 250
updates), one update per env step after `--learning-starts` uniform random steps (policy checkpoints off on
both sides: the reference then trains every step, and the number of updates per env step is the same), the same
torch thread count and the same number of env steps. Each run is its own subprocess.

Ours runs twice: `ours` with the fast update path (policies/td7_fast.py; bf16 on CPUs with hardware bf16 --
AMX or AVX512-BF16 -- else fp32, as fast_path=auto picks; at 2 threads its two-thread schedule, each op
single-threaded) and `ours-plain` with the plain torch update (fast_path=off; at 2 threads torch's intra-op
threads, as the reference).

Reported per run: steady env steps/s (wall) and per CPU-second, update-only rate on a full buffer, and the
update-only rate as a % of the fp32 matmul ceiling measured in the same invocation at the update's shapes
(FLOPs counted by `update_flops`), and of the bf16 ceiling where the CPU has hardware bf16. Per-CPU-second
figures are the ones to compare on a shared machine.

Run:  .venv/bin/python benchmarks/bench_td7.py --reference /path/to/TD7 --threads 1 2 [--steps 1500] [--repeat 3]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_td3_hopper import _time_updates  # noqa: E402 -- the sibling benchmark's update timer

ENV_ID = 'Hopper-v5'
OBS, ACT, H, ZS, BATCH = 11, 3, 256, 256, 256
# ours: the fast update path (fast_path=auto: bf16 where the CPU has it, else fp32); ours-plain: the plain torch update
RUNS = ('reference', 'ours-plain', 'ours')


def update_flops(obs=OBS, act=ACT, h=H, zs=ZS, batch=BATCH, policy_delay=2):
    """Multiply-adds x2 of one TD7 update (what the products need, counted per layer):
    encoder: f(s') forward; f(s), g(zs, a) forward + weight and input grads;
    critic target: f_target(s'), target actor, g_target, twin target critics, f_fixed(s), g_fixed forward;
    critic: twin forward + weight grads + hidden input grads;
    actor (every policy_delay): actor forward + weight grads + hidden input grads, g_fixed and twin critics
    forward + input grads."""
    f = [(obs, h), (h, h), (h, zs)]
    g = [(zs + act, h), (h, h), (h, zs)]
    pi = [(obs, h), (h + zs, h), (h, h), (h, act)]
    q = [(obs + act, h), (h + 2 * zs, h), (h, h), (h, 1)]
    fwd = lambda ls: sum(2 * a * b for a, b in ls)
    dx = lambda ls: sum(2 * a * b for a, b in ls[1:])
    encoder = fwd(f) + (2 * fwd(f) + dx(f)) + (2 * fwd(g) + dx(g))
    target = fwd(f) + fwd(pi) + fwd(g) + 2 * fwd(q) + fwd(f) + fwd(g)
    critic = 2 * (2 * fwd(q) + dx(q))
    actor = (2 * fwd(pi) + dx(pi)) + 2 * fwd(g) + 2 * 2 * fwd(q)
    return batch * (encoder + target + critic + actor / policy_delay)


class Clock:
    def __init__(self, learning_starts, warmup, steps):
        self.marks = {learning_starts + warmup: 'warm', learning_starts + warmup + steps: 'end'}
        self.t = {}

    def __call__(self, step, updates):
        name = self.marks.get(step)
        if name:
            self.t[name] = (time.perf_counter(), time.process_time(), updates)

    def report(self, steps):
        (tw, cw, uw), (te, ce, ue) = self.t['warm'], self.t['end']
        return {'steps_per_s': steps / (te - tw), 'steps_per_cpu_s': steps / (ce - cw),
                'updates_per_s': (ue - uw) / (te - tw)}


def child_reference(args):
    """The adapter: Gymnasium's step/reset API around the reference agent (it was written for old gym)."""
    import gymnasium as gym
    import numpy as np
    import torch
    torch.set_num_threads(args.threads)
    sys.path.insert(0, os.path.abspath(args.reference))
    import TD7 as reference   # noqa: N813 -- the reference module's own name
    env = gym.make(ENV_ID)
    torch.manual_seed(0)
    np.random.seed(0)
    agent = reference.Agent(OBS, ACT, float(env.action_space.high[0]))
    clock = Clock(args.learning_starts, args.warmup, args.steps)
    obs, _ = env.reset(seed=0)
    for t in range(1, args.total + 1):
        act = agent.select_action(np.array(obs)) if t > args.learning_starts else env.action_space.sample()
        next_obs, rew, terminated, truncated, _ = env.step(act)
        agent.replay_buffer.add(obs, act, next_obs, rew, float(terminated))
        obs = next_obs
        if t > args.learning_starts:
            agent.train()
        if terminated or truncated:
            obs, _ = env.reset()
        clock(t, agent.training_steps)
    out = clock.report(args.steps)
    out['update_only_per_s'], out['update_only_per_cpu_s'] = _time_updates(agent.train, args.update_reps)
    return out


def child_ours(args, fast_path='auto'):
    import torch
    torch.set_num_threads(args.threads)
    from policies import td7
    from policies.config import load_config
    cfg = load_config('td7', ENV_ID, None, [
        'learning_starts=%d' % args.learning_starts, 'policy_checkpoints=false', 'threads=%d' % args.threads,
        'eval_every=%d' % (10 * args.total), 'eval_episodes=1', 'checkpoint_every=%d' % (10 * args.total),
        'save_replay=false', 'tensorboard=false', 'progress=false', 'keep_best=false',
        'total_steps=%d' % args.total, 'buffer_size=%d' % args.total, 'fast_path=%s' % fast_path])
    clock = Clock(args.learning_starts, args.warmup, args.steps)
    seen = {}

    def on_step(step, agent, buffer):
        seen.update(agent=agent, buffer=buffer)
        clock(step, agent.updates)

    with tempfile.TemporaryDirectory() as d:
        cfg.update(run_dir=d, command='bench')
        td7.train(cfg, on_step=on_step)
    out = clock.report(args.steps)
    agent, buffer = seen['agent'], seen['buffer']
    out['bf16'] = float(agent.fast_path == 'bf16')
    out['update_only_per_s'], out['update_only_per_cpu_s'] = _time_updates(lambda: agent.train_step(buffer),
                                                                            args.update_reps)
    # LAP's share: a draw and a priority write at 1M entries
    from policies.lap import LAPReplay
    big = LAPReplay(1_000_000, OBS, ACT, seed=0)
    big.size = big.capacity
    big.tree.load_leaves(torch.rand(big.capacity, generator=torch.Generator().manual_seed(0)).double().numpy() + 1)
    p = torch.rand(BATCH).double() + 1

    def lap_cycle():
        big.sample(BATCH)
        big.update_priority(p)
    lap_rate, _ = _time_updates(lap_cycle, 200)
    out['lap_ms_at_1M'] = 1e3 / lap_rate
    return out


def child_ceiling(args):
    import torch
    from policies.cpu import cpu_has_fast_bf16
    torch.set_num_threads(args.threads)
    out = {}
    shapes = {'hidden': (BATCH, H, H), 'critic_in': (BATCH, H + 2 * ZS, H)}
    # bf16 only where it runs in hardware: emulated, it is no ceiling (and takes minutes)
    dtypes = {'fp32': torch.float32, 'bf16': torch.bfloat16} if cpu_has_fast_bf16() else {'fp32': torch.float32}
    for name, dtype in dtypes.items():
        for label, (m, k, n) in shapes.items():
            a, b = torch.randn(m, k).to(dtype), torch.randn(k, n).to(dtype)
            torch.mm(a, b)
            best_cpu = float('inf')
            for _ in range(5):
                c = time.process_time()
                for _ in range(200):
                    torch.mm(a, b)
                best_cpu = min(best_cpu, (time.process_time() - c) / 200 / args.threads)
            out['%s_%s_cpu_gflops' % (name, label)] = 2 * m * k * n / best_cpu / 1e9
    return out


def child(args):
    out = {'reference': child_reference, 'ours': child_ours, 'ours-plain': lambda a: child_ours(a, 'off'),
           'ceiling': child_ceiling}[args.child](args)
    print('RESULT ' + json.dumps(out), flush=True)


def _median(results):
    """Per key, the median over a list of result dicts with the same keys."""
    results = list(results)
    return {k: statistics.median(r[k] for r in results) for k in results[0]}


def run_child(args, name, threads):
    cmd = [sys.executable, os.path.abspath(__file__), '--child', name, '--threads', str(threads),
           '--steps', str(args.steps), '--warmup', str(args.warmup), '--learning-starts', str(args.learning_starts),
           '--update-reps', str(args.update_reps), '--reference', args.reference]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONPATH=ROOT)
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    for line in p.stdout.splitlines():
        if line.startswith('RESULT '):
            return json.loads(line[len('RESULT '):])
    raise SystemExit('%s (threads=%d) failed:\n%s\n%s' % (name, threads, p.stdout[-2000:], p.stderr[-4000:]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--reference', required=True, help='path of a checkout of sfujim/TD7 (TD7.py, buffer.py)')
    ap.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--steps', type=int, default=1500, help='measured env steps (after learning starts + warm-up)')
    ap.add_argument('--warmup', type=int, default=100)
    ap.add_argument('--learning-starts', type=int, default=3000)
    ap.add_argument('--update-reps', type=int, default=100)
    ap.add_argument('--repeat', type=int, default=1, help='rounds of all runs; each number is the median')
    ap.add_argument('--json', help='also write all numbers here')
    ap.add_argument('--child', help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.total = args.learning_starts + args.warmup + args.steps
    if args.child:
        args.threads = args.threads[0]
        return child(args)
    if not os.path.exists(os.path.join(args.reference, 'TD7.py')):
        raise SystemExit('bench_td7: %s has no TD7.py (pass a checkout of sfujim/TD7)' % args.reference)
    from detctl_ros.ros_env import isolate_dds
    isolate_dds()
    flops = update_flops()
    print('TD7 %s, published settings, 1 update/step after %d random steps, warm-up %d, measured %d steps; '
          '%.3f GFLOP/update' % (ENV_ID, args.learning_starts, args.warmup, args.steps, flops / 1e9))
    print('load average at start: %s' % ' '.join('%.1f' % x for x in os.getloadavg()))
    everything = {'flops_per_update': flops, 'args': vars(args), 'runs': {}}
    for threads in args.threads:
        # --repeat: the runs in turn, that many rounds, and each number the median over its rounds; on a
        # host whose speed drifts (shared cores) a slow spell then lands in one round of every run, not in
        # all the measurements of one
        rounds = []
        for _ in range(args.repeat):
            rounds.append({name: run_child(args, name, threads) for name in ('ceiling',) + RUNS})
        ceil, runs = _median(r['ceiling'] for r in rounds), {n: _median(r[n] for r in rounds) for n in RUNS}
        everything['runs'][threads] = {'ceiling': ceil, **runs, 'rounds': rounds}
        # the ceiling at the update's mix of shapes: the slower of its two product shapes (conservative)
        ceiling = {d: min(ceil['%s_%s_cpu_gflops' % (d, s)] for s in ('hidden', 'critic_in')) * 1e9 / flops
                   for d in ('fp32', 'bf16') if '%s_hidden_cpu_gflops' % d in ceil}
        print('\n== %d thread(s) ==  fp32 matmul GFLOP/s per CPU-s (x threads): 256x256@256x256 %.0f, '
              '256x768@768x256 %.0f -> ceiling %.1f updates per CPU-s' % (
                  threads, ceil['fp32_hidden_cpu_gflops'], ceil['fp32_critic_in_cpu_gflops'], ceiling['fp32']))
        if 'bf16' in ceiling:
            print('   bf16 in hardware: matmul GFLOP/s per CPU-s 256x256@256x256 %.0f, 256x768@768x256 %.0f -> '
                  'ceiling %.1f updates per CPU-s' % (ceil['bf16_hidden_cpu_gflops'], ceil['bf16_critic_in_cpu_gflops'],
                                                     ceiling['bf16']))
        print('%-15s %8s %6s %9s %6s %9s %6s %10s %6s %6s %7s' % (
            'run', 'steps/s', 'x ref', 'st/cpu-s', 'x ref', 'upd/cpu-s', 'x ref', 'upd/s wall', '%fp32', '%bf16',
            'LAP ms'))
        ref = runs['reference']
        for name in RUNS:
            r = runs[name]
            pct = {d: '%5.0f%%' % (100 * r['update_only_per_cpu_s'] * threads / c) for d, c in ceiling.items()}
            label = name + (' [bf16]' if r.get('bf16') else ' [fp32]' if name == 'ours' else '')
            print('%-15s %8.1f %5.2fx %9.1f %5.2fx %9.1f %5.2fx %10.1f %6s %6s %7s' % (
                label, r['steps_per_s'], r['steps_per_s'] / ref['steps_per_s'], r['steps_per_cpu_s'],
                r['steps_per_cpu_s'] / ref['steps_per_cpu_s'], r['update_only_per_cpu_s'],
                r['update_only_per_cpu_s'] / ref['update_only_per_cpu_s'], r['update_only_per_s'], pct['fp32'],
                pct.get('bf16', '-'), '%.2f' % r['lap_ms_at_1M'] if 'lap_ms_at_1M' in r else '-'))
        if args.repeat > 1:
            ratios = lambda n: [r[n]['steps_per_s'] / r['reference']['steps_per_s'] for r in rounds]
            print('steps/s x ref, per round: %s' % '; '.join(
                '%s %s' % (n, ' '.join('%.2fx' % x for x in ratios(n))) for n in RUNS[1:]))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(everything, f, indent=2)


if __name__ == '__main__':
    main()
