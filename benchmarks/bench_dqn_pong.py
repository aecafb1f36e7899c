"""SB3 DQN vs detctl's DQN on PongNoFrameskip-v4, side by side in one invocation.

Same work for both: Nature CNN, batch 32, one update every 4 agent steps, target sync every 1000 steps,
Adam lr 1e-4, epsilon 1.0 -> 0.01 over 10 % of the run, the standard Atari wrappers (no-op starts, skip 4 +
max-pool, 84x84 grey, stack 4, episodic life, reward clipping), same torch thread count, CPU. Each runs in
its own subprocess (so peak RSS is its own) and prints agent steps/s, frames/s (x4 frame skip), peak RSS,
and a per-part cost breakdown (env step, greedy action, one update) to show what limits the rate.

Needs the benchmark-only dependency:  .venv/bin/pip install --no-deps -r requirements-bench.txt
Run:  .venv/bin/python benchmarks/bench_dqn_pong.py [--steps 5000] [--learning-starts 1000] [--threads 1]
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

ENV_ID = 'PongNoFrameskip-v4'
FRAME_SKIP = 4


def _peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _time_per_call(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1000.0


def child_ours(args):
    import numpy as np
    import torch
    torch.set_num_threads(args.threads)
    from policies import atari
    from policies.checkpoint import load_manifest
    from policies.config import load_config
    from policies.dqn import DQN, train
    sets = ['total_steps=%d' % args.steps, 'learning_starts=%d' % args.learning_starts,
            'buffer_size=%d' % args.buffer_size, 'batch_size=32', 'train_every=4', 'gradient_steps=1',
            'target_update_every=1000', 'lr=1.0e-4', 'eps_fraction=0.1', 'eps_end=0.01', 'eval_every=0',
            'eval_episodes=0', 'checkpoint_every=%d' % (10 * args.steps), 'threads=%d' % args.threads,
            'tensorboard=false', 'seed=0', 'amp_bf16=%s' % ('true' if args.amp else 'false')]
    cfg = load_config('dqn', ENV_ID, None, sets)
    with tempfile.TemporaryDirectory() as d:
        cfg.update(run_dir=d, resume=None, command='bench', progress=False)
        final = train(cfg)
        timing = load_manifest(final)['timing']
    # Parts, measured after the run on the same process/threads.
    prep = atari.default_preprocessing(ENV_ID, cfg)
    env = atari.make_env(ENV_ID, prep, training=True, seed=0)
    obs, _ = env.reset(seed=0)

    def env_step():
        nonlocal obs
        obs, _, te, tr, _ = env.step(env.action_space.sample())
        if te or tr:
            obs, _ = env.reset()
    spec = {'type': 'q_network', 'n_actions': 6, 'dueling': False, 'head_hidden': 512, 'body': 'cnn',
            'in_channels': 4, 'size': 84, 'channels': [32, 64, 64], 'kernels': [8, 4, 3], 'strides': [4, 2, 1]}
    agent = DQN(spec, cfg)
    rng = np.random.default_rng(0)
    batch = {'obs': torch.from_numpy(rng.integers(0, 255, (32, 4, 84, 84), dtype=np.uint8)),
             'next_obs': torch.from_numpy(rng.integers(0, 255, (32, 4, 84, 84), dtype=np.uint8)),
             'act': torch.from_numpy(rng.integers(0, 6, 32)), 'rew': torch.zeros(32), 'done': torch.zeros(32)}
    parts = {'env_step_ms': _time_per_call(env_step, 300), 'act_ms': _time_per_call(lambda: agent.greedy(obs), 200),
             'update_ms': _time_per_call(lambda: agent.update(batch), 20)}
    return {'steps': timing['train_steps'], 'wall_s': timing['train_wall_s'], 'updates': timing['train_updates'],
            'parts': parts}


def child_sb3(args):
    import torch
    torch.set_num_threads(args.threads)
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack
    from policies.atari import register_ale
    register_ale()  # ALE ids for gym.make (SB3 uses its own AtariWrapper on top)
    env = VecFrameStack(make_atari_env(ENV_ID, n_envs=1, seed=0), n_stack=4)
    model = DQN('CnnPolicy', env, learning_rate=1e-4, buffer_size=args.buffer_size,
                learning_starts=args.learning_starts, batch_size=32, train_freq=4, gradient_steps=1,
                target_update_interval=1000, exploration_fraction=0.1, exploration_final_eps=0.01,
                optimize_memory_usage=False, device='cpu', seed=0, verbose=0)
    t = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t
    obs = env.reset()

    def env_step():
        nonlocal obs
        obs, *_ = env.step([env.action_space.sample()])
    parts = {'env_step_ms': _time_per_call(env_step, 300),
             'act_ms': _time_per_call(lambda: model.predict(obs, deterministic=True), 200),
             'update_ms': _time_per_call(lambda: model.train(gradient_steps=1, batch_size=32), 20)}
    return {'steps': args.steps, 'wall_s': wall, 'updates': int(model._n_updates), 'parts': parts}


def run_child(which, args):
    amp = which == 'ours-bf16'
    which = 'ours' if amp else which
    cmd = [sys.executable, os.path.abspath(__file__), '--child', which, '--steps', str(args.steps),
           '--learning-starts', str(args.learning_starts), '--buffer-size', str(args.buffer_size),
           '--threads', str(args.threads)] + (['--amp'] if amp else [])
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), MKL_NUM_THREADS=str(args.threads))
    out = subprocess.run(cmd, capture_output=True, text=True, env=env,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('RESULT ')]
    if out.returncode != 0 or not lines:
        sys.stderr.write(out.stdout[-3000:] + out.stderr[-3000:])
        raise SystemExit('%s benchmark child failed (exit %d)' % (which, out.returncode))
    return json.loads(lines[-1][len('RESULT '):])


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--steps', type=int, default=5000, help='agent steps per implementation')
    p.add_argument('--learning-starts', type=int, default=1000)
    p.add_argument('--buffer-size', type=int, default=100000)
    p.add_argument('--threads', type=int, default=1)
    p.add_argument('--bf16', action='store_true', help='also run ours with bf16 autocast updates (amp_bf16=true)')
    p.add_argument('--amp', action='store_true', help=argparse.SUPPRESS)
    p.add_argument('--child', choices=['ours', 'sb3'])
    args = p.parse_args()
    if args.child:
        res = (child_ours if args.child == 'ours' else child_sb3)(args)
        res['peak_rss_mib'] = _peak_rss_mib()
        print('RESULT ' + json.dumps(res), flush=True)
        return 0
    try:  # no ROS here, but keep the project rule: nothing of ours ever talks DDS beyond this machine
        from detctl_ros.ros_env import isolate_dds
        isolate_dds()
    except ImportError:
        pass
    import torch
    print('DQN on %s: %d agent steps (learning from step %d), batch 32, update every 4 steps, %d torch thread(s), '
          'CPU, torch %s' % (ENV_ID, args.steps, args.learning_starts, args.threads, torch.__version__), flush=True)
    results = {}
    for which in ('sb3', 'ours') + (('ours-bf16',) if args.bf16 else ()):
        results[which] = r = run_child(which, args)
        r['steps_per_s'] = r['steps'] / r['wall_s']
        print('  %-9s %7.1f agent steps/s %8.1f frames/s  %5d updates  peak RSS %6.0f MiB  | env step %.2f ms, '
              'act %.2f ms, update %.1f ms' % (which, r['steps_per_s'], r['steps_per_s'] * FRAME_SKIP, r['updates'],
                                                r['peak_rss_mib'], r['parts']['env_step_ms'], r['parts']['act_ms'],
                                                r['parts']['update_ms']), flush=True)
    ratio = results['ours']['steps_per_s'] / results['sb3']['steps_per_s']
    print('ratio ours/SB3: %.2fx agent steps/s (peak RSS %.2fx)' % (
        ratio, results['ours']['peak_rss_mib'] / results['sb3']['peak_rss_mib']))
    o = results['ours']['parts']
    per4 = {'env': 4 * o['env_step_ms'], 'inference': 4 * o['act_ms'], 'update': o['update_ms']}
    print('ours, per 4 agent steps once learning (greedy): env %.1f ms, inference <= %.1f ms, update %.1f ms '
          '-> limited by %s' % (per4['env'], per4['inference'], per4['update'], max(per4, key=per4.get)))
    if 'ours-bf16' in results:
        print('ratio ours-bf16/SB3: %.2fx agent steps/s (bf16 autocast updates, fp32 weights)' % (
            results['ours-bf16']['steps_per_s'] / results['sb3']['steps_per_s']))
    print(json.dumps({'ratio': ratio, **results}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
