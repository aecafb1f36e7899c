#!/usr/bin/env python3
"""A frame strip of a shipped actor's deterministic episode: N evenly spaced frames side by side, one small
PNG per MuJoCo task for RESULTS.md (the video is `detctl eval CKPT --video out.mp4`).

    MUJOCO_GL=osmesa .venv/bin/python results/frame_strip.py Hopper-v5 [--frames 8] [--seed 0]
    -> results/actors/Hopper-v5/frames.png   (episode seed 0, as in `detctl eval --seed 0`)
"""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('name', help='actor directory under results/actors (<env> or <env>-<variant>)')
    ap.add_argument('--frames', type=int, default=8)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--scale', type=int, default=2, help='keep every k-th pixel (smaller file)')
    args = ap.parse_args()
    os.environ.setdefault('MUJOCO_GL', 'osmesa')
    import imageio.v2 as imageio

    from policies.actor import load_actor
    from policies.ddpg import make_eval_env
    from policies.evaluate import run_episode
    ckpt = os.path.join(HERE, 'actors', args.name)
    actor = load_actor(ckpt)
    env = make_eval_env(actor.manifest, render_mode='rgb_array')
    frames = []
    try:
        ret, length = run_episode(actor, env, seed=args.seed, frames=frames, action_spec=actor.action_spec)
    finally:
        env.close()   # frees the GL context now, not in __del__ at exit (where OSMesa is already gone)
    frames = [np.asarray(f) for f in frames if f is not None]
    if not frames:
        raise SystemExit('no frames rendered (install libosmesa6; MUJOCO_GL=osmesa)')
    pick = np.linspace(0, len(frames) - 1, args.frames).round().astype(int)
    strip = np.concatenate([frames[i][::args.scale, ::args.scale] for i in pick], axis=1)
    out = os.path.join(ckpt, 'frames.png')
    imageio.imwrite(out, strip)
    print('%s: episode seed %d, return %.3f, %d steps; frames %s -> %s' % (
        args.name, args.seed, ret, length, pick.tolist(), out))


if __name__ == '__main__':
    main()
