"""Atari environments: the standard DQN preprocessing, built from Gymnasium / ale-py wrappers.

Pixels (Pong, Breakout, Boxing ``*NoFrameskip-v4``):
    AtariPreprocessing (random no-op starts, frame skip 4 with max-pool of the last two frames, 84x84
    greyscale) -> [training: EpisodicLife] -> FireReset -> [training: ClipReward] -> FrameStackObservation(4)
    -> observations (4, 84, 84) uint8.
RAM (VideoPinball, 128 bytes): NoopReset -> ActionRepeat -> [EpisodicLife] -> FireReset -> [ClipReward].

Episodic life and reward clipping are training-only: evaluation plays full games (all lives) and reports
the game's own score, capped at `eval_max_steps` agent steps (the seed caps at 10^4).

The same `preprocessing` dict is written into every checkpoint manifest, and `make_env(env_id, prep,
training=False)` rebuilds the evaluation env from it, so `detctl eval` sees exactly what training saw.
"""
import dataclasses

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation, RecordEpisodeStatistics, TimeLimit

from policies.config import ConfigError, defaults, option


@dataclasses.dataclass
class AtariOptions:
    """Observation and preprocessing keys of the algorithms that play Atari (DQN family, A3C); ignored elsewhere."""
    obs_type: str = option('pixels', 'pixels (a conv net on 84x84 frames) or ram (an MLP on the 128 bytes)',
                           choices=('pixels', 'ram'))
    noop_max: int = option(30, 'up to this many random no-ops at the start of a game')
    frame_skip: int = option(4, 'frames per agent step (max-pooled over the last two)')
    screen_size: int = option(84, 'frame side in pixels')
    frame_stack: int = option(4, 'frames per observation')
    terminal_on_life_loss: bool = option(True, 'a lost life ends the training episode (training only)')
    clip_rewards: bool = option(True, 'rewards clipped to their sign (training only)')
    fire_reset: str = option('auto', 'press FIRE after a reset: auto (games that need it) | on | off',
                             choices=('auto', 'on', 'off'))
    eval_max_steps: int = option(10_000, 'agent steps an evaluation game is capped at (the seed: 1e4)')

_registered = False


def register_ale():
    global _registered
    if not _registered:
        import ale_py
        gym.register_envs(ale_py)
        _registered = True


def is_atari(env_id):
    return 'NoFrameskip' in env_id or env_id.startswith('ALE/')


# Human scores for the report: the seed author's own 10-minute play (seed Table 6; Pong -4.5, Breakout 30,
# Boxing 5, VideoPinball 5210) and the literature's human reference (Mnih et al. 2015, Extended Data Table 2).
HUMAN_SCORES = {
    'Pong': {'seed_human': -4.5, 'nature_human': 9.3, 'random': -20.7},
    'Breakout': {'seed_human': 30.0, 'nature_human': 31.8, 'random': 1.7},
    'Boxing': {'seed_human': 5.0, 'nature_human': 4.3, 'random': 0.1},
    'VideoPinball': {'seed_human': 5210.0, 'nature_human': 17298.0, 'random': 16257.0},
}


def game_name(env_id):
    name = env_id.split('/')[-1]
    for suffix in ('NoFrameskip-v4', '-v5', '-ram'):
        name = name.replace(suffix, '')
    return name


def human_scores(env_id):
    return HUMAN_SCORES.get(game_name(env_id))


class EpisodicLife(gym.Wrapper):
    """Training only: a lost life ends the episode for the learner, but the game resets only when it is over.

    Gives the value function a terminal signal per life without the cost of a full reset each time.
    """

    def __init__(self, env):
        super().__init__(env)
        self.lives = 0
        self.game_over = True

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.game_over = terminated or truncated
        lives = self.env.unwrapped.ale.lives()
        if 0 < lives < self.lives:
            terminated = True
        self.lives = lives
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs):
        if self.game_over:
            obs, info = self.env.reset(**kwargs)
        else:
            # Continue the same game from the state after the lost life (one no-op to get an observation).
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset(**kwargs)
        self.game_over = False
        self.lives = self.env.unwrapped.ale.lives()
        return obs, info


class FireReset(gym.Wrapper):
    """Press FIRE after reset (and, when `on_life_loss`, after each lost life) in games that wait for it.

    Breakout does nothing until FIRE; a greedy evaluation policy that never picks FIRE would otherwise
    stand still until the step cap.
    """

    def __init__(self, env, on_life_loss=False):
        super().__init__(env)
        self.on_life_loss = on_life_loss
        self.lives = 0

    def _fire(self, **kwargs):
        obs, _, terminated, truncated, info = self.env.step(1)
        if terminated or truncated:
            obs, info = self.env.reset(**kwargs)
        return obs, info

    def reset(self, **kwargs):
        self.env.reset(**kwargs)
        obs, info = self._fire(**kwargs)
        self.lives = self.env.unwrapped.ale.lives()
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        lives = self.env.unwrapped.ale.lives()
        if self.on_life_loss and 0 < lives < self.lives and not (terminated or truncated):
            obs, r2, terminated, truncated, info = self.env.step(1)
            reward += r2
        self.lives = lives
        return obs, reward, terminated, truncated, info


class ClipReward(gym.RewardWrapper):
    """Training only: reward -> sign(reward), so one learning rate fits every game's score scale."""

    def reward(self, reward):
        return float(np.sign(reward))


class NoopReset(gym.Wrapper):
    """Random number (1..noop_max) of no-ops after reset: varied starts (RAM path; pixels use AtariPreprocessing)."""

    def __init__(self, env, noop_max=30):
        super().__init__(env)
        self.noop_max = noop_max

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        n = int(self.env.unwrapped.np_random.integers(1, self.noop_max + 1)) if self.noop_max > 0 else 0
        for _ in range(n):
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset()
        return obs, info


class ActionRepeat(gym.Wrapper):
    """Repeat each action `skip` frames, summing reward; the observation is the last frame's (RAM path)."""

    def __init__(self, env, skip=4):
        super().__init__(env)
        self.skip = skip

    def step(self, action):
        total = 0.0
        for _ in range(self.skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += reward
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


def default_preprocessing(env_id, cfg):
    """The preprocessing dict (stored in the manifest) for env_id from config keys (AtariOptions' defaults for
    any left out); None for non-Atari."""
    if not is_atari(env_id):
        return None
    o = {**defaults(AtariOptions), **{k: v for k, v in cfg.items() if k in defaults(AtariOptions)}}
    if o['obs_type'] not in ('pixels', 'ram'):
        raise ConfigError('obs_type must be "pixels" or "ram", got %r' % o['obs_type'])
    prep = {
        'kind': 'atari-' + o['obs_type'],
        'noop_max': int(o['noop_max']),
        'frame_skip': int(o['frame_skip']),
        'terminal_on_life_loss': bool(o['terminal_on_life_loss']),  # training only
        'clip_rewards': bool(o['clip_rewards']),  # training only
        'fire_reset': o['fire_reset'],
        'eval_max_steps': int(o['eval_max_steps']),
    }
    if o['obs_type'] == 'pixels':
        prep.update(screen_size=int(o['screen_size']), frame_stack=int(o['frame_stack']))
    return prep


def _needs_fire(env, setting):
    if setting in (True, 'on', False, 'off'):   # manifests written before typed configs hold booleans
        return setting in (True, 'on')
    meanings = env.unwrapped.get_action_meanings()
    return len(meanings) >= 3 and meanings[1] == 'FIRE'


def make_env(env_id, prep, training, render_mode=None, seed=None, env_kwargs=None):
    """Atari env with the preprocessing `prep` (see default_preprocessing); `training` adds the training-only
    wrappers (episodic life, reward clipping), evaluation adds the step cap and full games."""
    register_ale()
    kwargs = dict(env_kwargs or {})
    if render_mode:
        kwargs['render_mode'] = render_mode
    kind = prep['kind']
    if kind == 'atari-pixels':
        # Greyscale core observation: AtariPreprocessing reads the screen itself, so skip building RGB frames.
        kwargs.setdefault('obs_type', 'grayscale')
        env = gym.make(env_id, **kwargs)
        env = AtariPreprocessing(env, noop_max=prep['noop_max'], frame_skip=prep['frame_skip'],
                                 screen_size=prep['screen_size'], terminal_on_life_loss=False,
                                 grayscale_obs=True, scale_obs=False)
    elif kind == 'atari-ram':
        kwargs['obs_type'] = 'ram'
        if env_id.startswith('ALE/'):
            kwargs.setdefault('frameskip', 1)
            kwargs.setdefault('repeat_action_probability', 0.0)
        env = gym.make(env_id, **kwargs)
        env = NoopReset(env, prep['noop_max'])
        env = ActionRepeat(env, prep['frame_skip'])
    else:
        raise ValueError('unknown Atari preprocessing kind %r' % kind)
    if training:
        # Inside EpisodicLife, so info['episode'] reports whole games with the unclipped score.
        env = RecordEpisodeStatistics(env)
    if training and prep['terminal_on_life_loss']:
        env = EpisodicLife(env)
    if _needs_fire(env, prep.get('fire_reset', 'auto')):
        env = FireReset(env, on_life_loss=not training)
    if training and prep['clip_rewards']:
        env = ClipReward(env)
    if kind == 'atari-pixels':
        env = FrameStackObservation(env, prep['frame_stack'])
    if not training:
        env = TimeLimit(env, max_episode_steps=prep['eval_max_steps'])
    if seed is not None:
        env.action_space.seed(seed)
    return env
