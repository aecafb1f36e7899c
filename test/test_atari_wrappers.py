"""Atari wrapper stack on the real ALE: (4, 84, 84) uint8 stacks, episodic life in training only, eval full games."""
import numpy as np

from policies import atari


def _prep(**over):
    return atari.default_preprocessing('BreakoutNoFrameskip-v4', over)


def test_pixel_stack_shape_dtype_and_fire_on_reset():
    env = atari.make_env('BreakoutNoFrameskip-v4', _prep(), training=True, seed=0)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert env.observation_space.shape == (4, 84, 84)
    # After reset every slot holds the reset frame (FrameStackObservation pads with it).
    assert all(np.array_equal(obs[0], obs[k]) for k in range(4))
    obs2, *_ = env.step(0)
    assert np.array_equal(obs2[:3], obs[1:])  # stack shifts by one frame per agent step
    names = [type(w).__name__ for w in _chain(env)]
    assert names[:6] == ['FrameStackObservation', 'ClipReward', 'FireReset', 'EpisodicLife',
                         'RecordEpisodeStatistics', 'AtariPreprocessing']


def _chain(env):
    while hasattr(env, 'env'):
        yield env
        env = env.env


def test_training_env_ends_episode_on_life_loss_and_resumes_same_game():
    env = atari.make_env('BreakoutNoFrameskip-v4', _prep(), training=True, seed=1)
    env.reset(seed=1)
    ale = env.unwrapped.ale
    lives0 = ale.lives()
    rng = np.random.default_rng(0)
    for _ in range(5000):
        obs, r, terminated, truncated, info = env.step(int(rng.integers(4)))
        assert r in (-1.0, 0.0, 1.0)  # clipped in training
        if terminated:
            break
    assert terminated and ale.lives() == lives0 - 1 and 'episode' not in info  # a life, not the game
    frame_before = ale.getEpisodeFrameNumber()
    obs, info = env.reset()
    assert ale.lives() == lives0 - 1, 'reset after a lost life must not restart the game'
    assert ale.getEpisodeFrameNumber() > frame_before
    assert obs.shape == (4, 84, 84) and all(np.array_equal(obs[0], obs[k]) for k in range(4))


def test_eval_env_plays_all_lives_unclipped_with_cap():
    prep = _prep(eval_max_steps=20000)
    env = atari.make_env('BreakoutNoFrameskip-v4', prep, training=False, seed=2)
    env.reset(seed=2)
    ale = env.unwrapped.ale
    lives0, lost = ale.lives(), 0
    rng = np.random.default_rng(1)
    for n in range(20000):
        obs, r, terminated, truncated, info = env.step(int(rng.integers(4)))
        if ale.lives() < lives0 - lost:
            lost += 1
        if terminated or truncated:
            break
    assert terminated and ale.game_over() and lost == lives0  # the episode is the whole game
    names = [type(w).__name__ for w in _chain(env)]
    assert 'EpisodicLife' not in names and 'ClipReward' not in names and names[0] == 'TimeLimit'


def test_ram_env_vector_uint8():
    prep = atari.default_preprocessing('VideoPinballNoFrameskip-v4', {'obs_type': 'ram'})
    env = atari.make_env('VideoPinballNoFrameskip-v4', prep, training=True, seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (128,) and obs.dtype == np.uint8
    f0 = env.unwrapped.ale.getEpisodeFrameNumber()
    env.step(0)
    assert env.unwrapped.ale.getEpisodeFrameNumber() - f0 == prep['frame_skip']


def test_ale_v5_ram_env_id_builds():
    prep = atari.default_preprocessing('ALE/VideoPinball-v5', {'obs_type': 'ram'})
    env = atari.make_env('ALE/VideoPinball-v5', prep, training=False, seed=0)
    assert env.reset(seed=0)[0].shape == (128,)
    assert env.unwrapped._frameskip == 1 and atari.human_scores('ALE/VideoPinball-v5')['seed_human'] == 5210.0
