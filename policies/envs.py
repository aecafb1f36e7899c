"""Environment construction and the specs written into manifests, for every algorithm: vector-observation tasks
(MuJoCo, classic control) here, Atari through policies/atari.py."""
import gymnasium as gym
import numpy as np


def make_env(env_id, env_kwargs=None, render_mode=None, randomize=None):
    """`randomize`: the training config's domain randomisation mapping (policies/randomization.py); give it
    for training envs only, never for an evaluation env."""
    kwargs = dict(env_kwargs or {})
    if render_mode:
        kwargs['render_mode'] = render_mode
    env = gym.make(env_id, **kwargs)
    if render_mode:
        follow_with_track_camera(env)
    if randomize:
        from policies.randomization import randomize as randomized
        env = randomized(env, randomize)
    return env


def follow_with_track_camera(env):
    """Render MuJoCo envs through the model's own `track` camera (it follows the body's centre of mass).
    Gymnasium 1.x renders with a free camera at the default config instead, which stays where the episode
    began: a hopper or an ant walks out of the picture within a few hundred steps."""
    renderer = getattr(env.unwrapped, 'mujoco_renderer', None)
    model = getattr(env.unwrapped, 'model', None)
    if renderer is None or model is None:
        return
    import mujoco
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, 'track')
    if cam >= 0:
        renderer.camera_id = cam


def generic_spec(env):
    """Spec for envs without a MuJoCo joint model (e.g. Pendulum): elements named by index."""
    obs_dim = int(np.prod(env.observation_space.shape))
    a = env.action_space
    return {
        'observation_spec': {'dim': obs_dim, 'ros_observable': False,
                             'elements': [{'source': 'env', 'index': i} for i in range(obs_dim)]},
        'action_spec': {'low': a.low.tolist(), 'high': a.high.tolist(), 'joints': None},
    }


def env_spec_for(env_id, env_kwargs, env):
    """The observation/action spec written into manifests: sim_bridge's joint-level one for MuJoCo envs."""
    if not hasattr(env.unwrapped, 'model') or not hasattr(env.unwrapped, 'data'):
        return generic_spec(env)
    from sim_bridge.spec import env_spec_from_env
    return env_spec_from_env(env)


def applied_action(action, action_spec):
    """The ctrl the simulator actually receives on the ROS path (policy effort -> bridge ctrl).

    Going through the same conversion offline makes `detctl eval` and the topic path bit-identical.
    """
    if action_spec.get('gear') is None:
        return np.clip(action, action_spec['low'], action_spec['high'])
    from sim_bridge.spec import ctrl_to_effort, effort_to_ctrl
    return effort_to_ctrl(action_spec, ctrl_to_effort(action_spec, action))


def make_eval_env(manifest, render_mode=None):
    """The evaluation env a checkpoint was trained for: Atari with its recorded preprocessing, else plain."""
    prep = manifest.get('preprocessing')
    if prep:
        from policies import atari
        return atari.make_env(manifest['env_id'], prep, training=False, render_mode=render_mode,
                              env_kwargs=manifest.get('env_kwargs'))
    return make_env(manifest['env_id'], manifest.get('env_kwargs'), render_mode=render_mode)


# ---- discrete-action tasks (the DQN family, discrete A3C) ----

def obs_kind(cfg):
    """'vector' (classic control), 'pixels' or 'ram' (Atari, by the config's obs_type)."""
    from policies import atari
    if not atari.is_atari(cfg['env_id']):
        return 'vector'
    return 'pixels' if cfg.get('obs_type', 'pixels') == 'pixels' else 'ram'


def make_discrete_train_env(cfg, prep):
    """Training env: Atari with `prep` (training-only wrappers on), else the plain env with episode stats."""
    if prep is not None:
        from policies import atari
        return atari.make_env(cfg['env_id'], prep, training=True, seed=cfg['seed'], env_kwargs=cfg.get('env_kwargs'))
    return gym.wrappers.RecordEpisodeStatistics(gym.make(cfg['env_id'], **(cfg.get('env_kwargs') or {})))


def discrete_observation_spec(env, kind):
    shape = [int(s) for s in env.observation_space.shape]
    return {'shape': shape, 'dim': int(np.prod(shape)), 'dtype': str(env.observation_space.dtype),
            'kind': kind, 'ros_observable': False}


def discrete_action_spec(env):
    meanings = env.unwrapped.get_action_meanings() if hasattr(env.unwrapped, 'get_action_meanings') else None
    return {'type': 'discrete', 'n': int(env.action_space.n), 'meanings': meanings, 'low': None, 'joints': None}
