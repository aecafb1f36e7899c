"""Environment construction and the specs written into manifests, for every algorithm: vector-observation tasks
(MuJoCo, classic control) here, Atari through policies/atari.py."""
import dataclasses

import gymnasium as gym
import numpy as np

from policies.action_history import History
from policies.config import ConfigError, RunOptions, option
from policies.randomization import KEYS as RANDOMIZE_KEYS


@dataclasses.dataclass
class ContinuousControlOptions(RunOptions):
    """The keys of the continuous-control algorithms (DDPG / TD3, TD7) that shape the training env."""
    randomize: dict = option(dict.fromkeys(RANDOMIZE_KEYS), 'domain randomisation of the training env only '
                             '(policies/randomization.py); each key null (off), a number or [lo, hi] per episode')
    action_history: int = option(0, 'the actor also reads its last k commanded actions (policies/action_history.py;'
                                 ' 0: the env observation alone)')
    observation_history: int = option(0, 'the actor also reads its last m observations, after its last actions (a '
                                      'varying delay shows in them; policies/action_history.py)')


def make_training_env(cfg):
    """The training env of a ContinuousControlOptions config (a dataclass or its dict): randomised, and
    extended by the action and observation history, outermost, so it records the agent's commands before any
    delay."""
    get = cfg.get if isinstance(cfg, dict) else lambda k: getattr(cfg, k)
    counts = {}
    for key in ('action_history', 'observation_history'):
        counts[key] = get(key) or 0
        if isinstance(counts[key], bool) or not isinstance(counts[key], int) or counts[key] < 0:
            raise ConfigError('%s counts control steps: 0 or more, not %r' % (key, counts[key]))
    return make_env(get('env_id'), get('env_kwargs'), randomize=get('randomize'), **counts)


def make_env(env_id, env_kwargs=None, render_mode=None, randomize=None, action_history=0, observation_history=0):
    """`randomize`: the training config's domain randomisation mapping (policies/randomization.py); give it
    for training envs only, never for an evaluation env. `action_history` / `observation_history`: k / m > 0
    extend the observation by the last k actions and the last m observations (training envs; served actors
    keep that record themselves)."""
    kwargs = dict(env_kwargs or {})
    if render_mode:
        kwargs['render_mode'] = render_mode
    env = gym.make(env_id, **kwargs)
    if render_mode:
        follow_with_track_camera(env)
    if randomize:
        from policies.randomization import randomize as randomized
        env = randomized(env, randomize)
    if action_history or observation_history:
        env = MemoryObservation(env, action_history, observation_history)
    return env


class MemoryObservation(gym.Wrapper):
    """Training env: observations extended by the last k actions given to `step` (the agent's commands) and
    the last m observations returned (policies/action_history.py lays them out)."""

    def __init__(self, env, steps, observations=0):
        super().__init__(env)
        a, o = env.action_space, env.observation_space
        if not isinstance(a, gym.spaces.Box) or not isinstance(o, gym.spaces.Box):
            raise ValueError('action_history / observation_history need Box observation and action spaces, not '
                             '%s / %s' % (o, a))
        low, high = o.low.reshape(-1).astype(np.float64), o.high.reshape(-1).astype(np.float64)
        self.history = History(steps, a.low, a.high, observations, low.size)
        self.observation_space = gym.spaces.Box(
            np.concatenate([low, -np.ones(self.history.n_actions)] + [low] * observations),
            np.concatenate([high, np.ones(self.history.n_actions)] + [high] * observations), dtype=np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.history.reset()
        return self.history.show(obs), info

    def step(self, action):
        self.history.push(action)
        obs, rew, terminated, truncated, info = self.env.step(action)
        return self.history.show(obs), rew, terminated, truncated, info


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
    """The observation/action spec written into manifests: sim_bridge's joint-level one for MuJoCo envs. The
    env's own observation: the history a training env appends is the actor's (manifest action_history,
    observation_history)."""
    while isinstance(env, MemoryObservation):
        env = env.env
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
