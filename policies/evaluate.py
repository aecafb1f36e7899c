"""Deterministic evaluation loop shared by every algorithm, with optional video."""
import numpy as np

from policies.envs import applied_action


def run_episode(policy, env, seed=None, max_steps=None, frames=None, action_spec=None):
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, 'reset'):   # an actor that remembers its last actions starts each episode afresh
        policy.reset()
    total, n = 0.0, 0
    while True:
        action = policy.act(obs)
        if action_spec is not None and action_spec.get('low') is not None:
            action = applied_action(action, action_spec)
        obs, rew, terminated, truncated, _ = env.step(action)
        total += float(rew)
        n += 1
        if frames is not None:
            frames.append(env.render())
        if terminated or truncated or (max_steps and n >= max_steps):
            return total, n


def evaluate(policy, env, episodes, seed=0, max_steps=None, frames=None, lengths=None):
    """Returns the list of episode returns; episode i is reset with seed + i (reproducible)."""
    action_spec = getattr(policy, 'action_spec', None)
    rets = []
    for i in range(episodes):
        r, n = run_episode(policy, env, seed=seed + i, max_steps=max_steps, frames=frames, action_spec=action_spec)
        rets.append(r)
        if lengths is not None:
            lengths.append(n)
    return rets


def write_video(frames, path, fps=30):
    import imageio.v2 as imageio
    frames = [np.asarray(f) for f in frames if f is not None]
    if not frames:
        raise RuntimeError('no frames were rendered (is MUJOCO_GL=osmesa set and libosmesa6 installed?)')
    with imageio.get_writer(path, fps=fps) as w:
        for f in frames:
            w.append_data(f)
    return path
