#!/usr/bin/env python3
"""How deep a MuJoCo env's feet sink into the floor as the robustness matrix scales friction.

MuJoCo's pyramidal friction cone (the default, and Hopper-v5's) regularises each pyramid edge, which mixes
the normal and the friction directions, so a larger friction coefficient also makes the contact softer along
the normal; the elliptic cone keeps the two apart. This prints, for each friction scale, the deepest contact
after the robot has stood still under zero effort for 60 control steps, under both cones, and, with
--actor, the deepest and the median contact over the first 300 steps (or until it falls) of the actor's
seed-0 episode. A depth is -mujoco's contact distance: negative is a gap still inside the contact margin.

    .venv/bin/python results/contact_softness.py Hopper-v5 --actor results/actors/Hopper-v5
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def depths(data):
    return [-data.contact[i].dist for i in range(data.ncon)]


def standing_depth_mm(env_id, scale, cone):
    import gymnasium as gym
    from policies.randomization import DomainRandomization
    env = DomainRandomization(gym.make(env_id), friction_scale=scale)
    env.unwrapped.model.opt.cone = cone
    env.reset(seed=0)
    for _ in range(60):
        env.step(np.zeros(env.action_space.shape))
    out = 1000.0 * max(depths(env.unwrapped.data) or [0.0])
    env.close()
    return out


def episode_depths_mm(actor_dir, env_id, scale, steps=300):
    import gymnasium as gym
    from policies.actor import load_actor
    from policies.randomization import DomainRandomization
    policy = load_actor(actor_dir)
    env = DomainRandomization(gym.make(env_id), friction_scale=scale)
    obs, _ = env.reset(seed=0)
    if hasattr(policy, 'reset'):
        policy.reset()
    seen = []
    for t in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        seen += depths(env.unwrapped.data)
        if terminated or truncated:
            break
    env.close()
    return 1000.0 * max(seen), 1000.0 * float(np.median(seen)), t + 1


def main(argv=None):
    import mujoco
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('env', nargs='?', default='Hopper-v5')
    p.add_argument('--scales', type=float, nargs='+', default=[0.7, 1.0, 1.2, 1.3])
    p.add_argument('--actor', help='also an actor episode per scale (an actor directory or checkpoint)')
    args = p.parse_args(argv)
    head = '| friction x | standing, pyramidal (mm) | standing, elliptic (mm) |'
    if args.actor:
        head += ' episode: deepest / median in contact (mm), steps |'
    print(head)
    print('|---' * head.count(' |') + '|')
    for s in args.scales:
        line = '| %.2f | %.1f | %.1f |' % (s, standing_depth_mm(args.env, s, mujoco.mjtCone.mjCONE_PYRAMIDAL),
                                           standing_depth_mm(args.env, s, mujoco.mjtCone.mjCONE_ELLIPTIC))
        if args.actor:
            line += ' %.1f / %.1f, %d |' % episode_depths_mm(args.actor, args.env, s)
        print(line)


if __name__ == '__main__':
    main()
