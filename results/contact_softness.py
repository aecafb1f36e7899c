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

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from policies.evaluate import run_episode  # noqa: E402
from policies.randomization import DomainRandomization  # noqa: E402


class ContactDepths(gym.Wrapper):
    """Records the depth of every contact (mm) after each step."""

    def __init__(self, env):
        super().__init__(env)
        self.seen = []

    def step(self, action):
        out = self.env.step(action)
        data = self.env.unwrapped.data
        self.seen += [-1000.0 * data.contact[i].dist for i in range(data.ncon)]
        return out


def friction_scaled(env_id, scale, cone=None):
    env = ContactDepths(DomainRandomization(gym.make(env_id), friction_scale=scale))
    if cone is not None:
        env.unwrapped.model.opt.cone = cone
    return env


def standing_depth_mm(env_id, scale, cone):
    env = friction_scaled(env_id, scale, cone)
    env.reset(seed=0)
    for _ in range(60):
        env.seen = []
        env.step(np.zeros(env.action_space.shape))
    env.close()
    return max(env.seen or [0.0])


def episode_depths_mm(policy, env_id, scale, steps=300):
    """The actor's seed-0 episode as `detctl eval` runs it (policies.evaluate.run_episode), its first `steps`."""
    env = friction_scaled(env_id, scale)
    _, length = run_episode(policy, env, seed=0, max_steps=steps, action_spec=getattr(policy, 'action_spec', None))
    env.close()
    return max(env.seen), float(np.median(env.seen)), length


def main(argv=None):
    import mujoco
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('env', nargs='?', default='Hopper-v5')
    p.add_argument('--scales', type=float, nargs='+', default=[0.7, 1.0, 1.2, 1.3])
    p.add_argument('--actor', help='also an actor episode per scale (an actor directory or checkpoint)')
    args = p.parse_args(argv)
    if args.actor:
        from policies.actor import load_actor
        policy = load_actor(args.actor)
    head = '| friction x | standing, pyramidal (mm) | standing, elliptic (mm) |'
    if args.actor:
        head += ' episode: deepest / median in contact (mm), steps |'
    print(head)
    print('|---' * head.count(' |') + '|')
    for s in args.scales:
        line = '| %.2f | %.1f | %.1f |' % (s, standing_depth_mm(args.env, s, mujoco.mjtCone.mjCONE_PYRAMIDAL),
                                           standing_depth_mm(args.env, s, mujoco.mjtCone.mjCONE_ELLIPTIC))
        if args.actor:
            line += ' %.1f / %.1f, %d |' % episode_depths_mm(policy, args.env, s)
        print(line)


if __name__ == '__main__':
    main()
