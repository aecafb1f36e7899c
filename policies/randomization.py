"""Domain randomisation of a Gymnasium env: body mass, friction, observation noise and action delay.

`DomainRandomization` draws each episode's perturbation at reset from the env's own seeded RNG
(`env.unwrapped.np_random`), so a run is reproducible from its seed, and a resume that restores that RNG
(policies.ddpg does) draws the same episodes again. Each setting is off (None), a fixed value, or a
[lo, hi] range drawn per episode:

- mass_scale: every body's mass and rotational inertia x s (a uniformly denser or lighter robot);
- friction_scale: every geom's friction coefficients (sliding, torsional, rolling) x s;
- obs_noise: Gaussian noise added to every observation element, sigma = s x that element's std, the std
  either given (`obs_std`, e.g. measured on nominal episodes) or the running std of the clean
  observations this wrapper has seen so far (Welford, over all episodes; zero until two were seen);
- action_delay: the env applies the action from k control steps before (k integer; zero effort for the
  first k steps of an episode), as a controller one or more periods behind its robot.

Model arrays are set from the nominal copy taken at construction, never compounded: each reset restores
and re-samples. Training uses it (policies.envs.make_env's `randomize`); evaluation envs never do, except
where the robustness matrix (policies.robustness) fixes one perturbation on purpose.
"""
import collections

import gymnasium as gym
import numpy as np

from policies.config import ConfigError

KEYS = ('mass_scale', 'friction_scale', 'obs_noise', 'action_delay')


def _range(name, value, integer=False, minimum=0.0):
    """None -> None; x -> (x, x); [lo, hi] -> (lo, hi). ValueError names the key and what is wrong."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ConfigError('randomize.%s must be a number or [lo, hi], not %r' % (name, value))
    if isinstance(value, (int, float)):
        lo = hi = value
    elif isinstance(value, (list, tuple)) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        lo, hi = value
    else:
        raise ConfigError('randomize.%s must be a number or [lo, hi], not %r' % (name, value))
    if integer and (int(lo) != lo or int(hi) != hi):
        raise ConfigError('randomize.%s counts control steps: integers, not %r' % (name, value))
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi or lo < minimum:
        raise ConfigError('randomize.%s needs %g <= lo <= hi (finite), got %r' % (name, minimum, value))
    return (int(lo), int(hi)) if integer else (float(lo), float(hi))


def parse_randomize(cfg):
    """The `randomize` config mapping -> {key: (lo, hi) or None}, or None when every key is off."""
    if cfg is None:
        return None
    if not isinstance(cfg, dict):
        raise ConfigError('randomize must be a mapping of %s, not %r' % (', '.join(KEYS), cfg))
    unknown = sorted(set(cfg) - set(KEYS))
    if unknown:
        raise ConfigError('randomize: unknown key(s) %s (known: %s)' % (', '.join(unknown), ', '.join(KEYS)))
    out = {k: _range(k, cfg.get(k), integer=(k == 'action_delay'), minimum=1e-6 if k.endswith('_scale') else 0.0)
           for k in KEYS}
    return out if any(v is not None for v in out.values()) else None


class RunningStd:
    """Per-element running mean/variance (Welford): the scale observation noise is relative to."""

    def __init__(self, dim):
        self.count = 0
        self.mean = np.zeros(dim)
        self.m2 = np.zeros(dim)

    def update(self, x):
        self.count += 1
        d = x - self.mean
        self.mean += d / self.count
        self.m2 += d * (x - self.mean)

    def std(self):
        return np.sqrt(self.m2 / self.count) if self.count >= 2 else np.zeros_like(self.mean)

    def state_array(self):
        """[count, mean..., m2...] as one float64 array (checkpoints keep it, so a resume is exact)."""
        return np.concatenate([[float(self.count)], self.mean, self.m2])

    def load_state_array(self, a):
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (1 + 2 * self.mean.size,):
            raise ValueError('running observation std: %d values for a %d-element observation'
                             % (a.size, self.mean.size))
        self.count, self.mean, self.m2 = int(a[0]), a[1:1 + self.mean.size].copy(), a[1 + self.mean.size:].copy()


class DomainRandomization(gym.Wrapper):
    def __init__(self, env, mass_scale=None, friction_scale=None, obs_noise=None, action_delay=None, obs_std=None):
        super().__init__(env)
        self.ranges = {'mass_scale': _range('mass_scale', mass_scale, minimum=1e-6),
                       'friction_scale': _range('friction_scale', friction_scale, minimum=1e-6),
                       'obs_noise': _range('obs_noise', obs_noise),
                       'action_delay': _range('action_delay', action_delay, integer=True)}
        model = getattr(env.unwrapped, 'model', None)
        if model is None and (mass_scale is not None or friction_scale is not None):
            raise ConfigError('randomize: mass_scale / friction_scale need a MuJoCo env; %s has no model'
                             % (env.spec.id if env.spec else env))
        self.model = model
        self.nominal = None if model is None else {
            'body_mass': model.body_mass.copy(), 'body_inertia': model.body_inertia.copy(),
            'geom_friction': model.geom_friction.copy()}
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise ConfigError('randomize: needs a Box observation space, not %s' % env.observation_space)
        obs_dim = int(np.prod(env.observation_space.shape))
        self.obs_std = None if obs_std is None else np.asarray(obs_std, dtype=np.float64).reshape(-1)
        if self.obs_std is not None and self.obs_std.shape != (obs_dim,):
            raise ConfigError('randomize: obs_std has %d elements, the observation %d' % (self.obs_std.size, obs_dim))
        self.running = RunningStd(obs_dim)
        a = env.action_space
        self.zero_action = np.clip(np.zeros(a.shape), a.low, a.high) if isinstance(a, gym.spaces.Box) else None
        self.episode = {}      # this episode's drawn values (also in the reset info, under 'randomization')
        self.pending = collections.deque()

    def _draw(self, rng, key):
        r = self.ranges[key]
        if r is None:
            return None
        lo, hi = r
        if lo == hi:
            return lo
        return int(rng.integers(lo, hi + 1)) if key == 'action_delay' else float(rng.uniform(lo, hi))

    def _apply_model(self, mass, friction):
        m, nom = self.model, self.nominal
        m.body_mass[:] = nom['body_mass'] * (1.0 if mass is None else mass)
        m.body_inertia[:] = nom['body_inertia'] * (1.0 if mass is None else mass)
        m.geom_friction[:] = nom['geom_friction'] * (1.0 if friction is None else friction)

    def _observe(self, obs):
        clean = np.asarray(obs, dtype=np.float64)
        self.running.update(clean.reshape(-1))
        sigma = self.episode.get('obs_noise')
        if not sigma:
            return obs
        std = self.obs_std if self.obs_std is not None else self.running.std()
        rng = self.env.unwrapped.np_random
        noisy = clean + (sigma * std * rng.standard_normal(std.shape)).reshape(clean.shape)
        return noisy.astype(np.asarray(obs).dtype, copy=False)

    def reset(self, *, seed=None, options=None):
        # the env reset first, so that a seed given here seeds the draws below too
        obs, info = self.env.reset(seed=seed, options=options)
        rng = self.env.unwrapped.np_random
        self.episode = {k: self._draw(rng, k) for k in KEYS}
        if self.model is not None and (self.ranges['mass_scale'] or self.ranges['friction_scale']):
            self._apply_model(self.episode['mass_scale'], self.episode['friction_scale'])
            # the reset state was computed with the old model; observations such as Humanoid's com inertia
            # depend on the masses, so recompute the state's derived quantities and the observation
            import mujoco
            mujoco.mj_forward(self.model, self.env.unwrapped.data)
            if hasattr(self.env.unwrapped, '_get_obs'):
                obs = self.env.unwrapped._get_obs()
        k = self.episode['action_delay'] or 0
        if k and self.zero_action is None:
            raise ConfigError('randomize.action_delay needs a Box action space')
        self.pending = collections.deque(self.zero_action.copy() for _ in range(k))
        info = dict(info, randomization=dict(self.episode))
        return self._observe(obs), info

    def step(self, action):
        if self.episode.get('action_delay'):
            self.pending.append(np.array(action, dtype=np.float64, copy=True))
            action = self.pending.popleft()
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, info


def find_randomization(env):
    """The DomainRandomization wrapper in env's wrapper chain, or None."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, DomainRandomization):
            return env
        env = env.env
    return None


def randomize(env, cfg):
    """env wrapped per the `randomize` config mapping (unchanged when it is absent or every key is off)."""
    ranges = parse_randomize(cfg)
    if ranges is None:
        return env
    return DomainRandomization(env, **ranges)
