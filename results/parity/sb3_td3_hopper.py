#!/usr/bin/env python3
"""Reference learning curve: Stable-Baselines3's TD3 on Hopper-v5 with the settings of our TD3 default
(policies/configs/td3/default.yaml): 400-300 ReLU nets, batch 256, lr 3e-4, 25k uniform-random steps, Gaussian
exploration noise 0.1, tau 0.005, policy delay 2, target smoothing 0.2 clipped at 0.5, one update per step.

Question it answers: is our TD3 on Hopper (results/parity/data/td3-*) learning as a well-tested
implementation does on this machine, or is there a shared defect? Evaluation as ours: every 10k steps,
5 deterministic episodes on a separate env seeded seed + 10000.

    .venv/bin/pip install --no-deps -r requirements-bench.txt
    .venv/bin/python results/parity/sb3_td3_hopper.py --seed 0 --steps 100000   # -> data/sb3-s0/evals.csv

Not resumable (SB3 saves with pickle, which this project never loads): the run is short, start it again.
"""
import argparse
import csv
import os
import time

import gymnasium as gym
import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--steps', type=int, default=100_000)
    ap.add_argument('--eval-every', type=int, default=10_000)
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    out = args.out or os.path.join(HERE, 'data', 'sb3-s%d' % args.seed)
    os.makedirs(out, exist_ok=True)
    env = gym.make('Hopper-v5')
    eval_env = gym.make('Hopper-v5')
    n = env.action_space.shape[0]
    rows = []

    def evaluate(model):
        rets = []
        for k in range(5):
            obs, _ = eval_env.reset(seed=args.seed + 10_000 + k)
            done, ret = False, 0.0
            while not done:
                a, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, _ = eval_env.step(a)
                ret += float(r)
                done = term or trunc
            rets.append(ret)
        return float(np.mean(rets)), float(np.std(rets))

    t0 = time.time()

    class Eval(BaseCallback):
        def _on_step(self):
            if self.num_timesteps % args.eval_every == 0:
                mean, std = evaluate(self.model)
                rows.append({'step': self.num_timesteps, 'mean': mean, 'std': std, 'episodes': 5,
                             'wall_s': round(time.time() - t0, 1)})
                with open(os.path.join(out, 'evals.csv'), 'w', newline='') as f:
                    w = csv.DictWriter(f, fieldnames=list(rows[0]))
                    w.writeheader()
                    w.writerows(rows)
                print('[sb3] step %d eval %.1f +- %.1f (%.0f s)' % (self.num_timesteps, mean, std, time.time() - t0),
                      flush=True)
            return True

    model = TD3('MlpPolicy', env, learning_rate=3e-4, buffer_size=1_000_000, learning_starts=25_000, batch_size=256,
                tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=0.2,
                target_noise_clip=0.5, action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)),
                policy_kwargs={'net_arch': [400, 300]}, seed=args.seed, device='cpu', verbose=0)
    model.learn(total_timesteps=args.steps, callback=Eval())
    print('[sb3] done: %d steps in %.0f s' % (args.steps, time.time() - t0))


if __name__ == '__main__':
    main()
