"""FrameReplay: stacks rebuilt from single frames equal the observations the real Atari env returned."""
import numpy as np
import pytest

from policies import atari
from policies.frame_replay import FrameReplay


def _play(env, replay, steps, rng, record):
    obs, _ = env.reset(seed=3)
    replay.start_episode(obs)
    for _ in range(steps):
        a = int(rng.integers(env.action_space.n))
        nxt, r, term, trunc, _ = env.step(a)
        write = bool(rng.random() < 0.8)
        replay.add(a, r, nxt, term, write=write)
        record[replay.ptr - 1 if replay.ptr else replay.capacity - 1] = (obs.copy(), a, r, nxt.copy(), term, write)
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
            replay.start_episode(obs)


@pytest.mark.parametrize('capacity', [5000, 300])  # 300 < steps: the ring wraps and overwrites
def test_rebuilt_stacks_equal_env_observations(capacity):
    prep = atari.default_preprocessing('BreakoutNoFrameskip-v4', {})
    env = atari.make_env('BreakoutNoFrameskip-v4', prep, training=True, seed=3)
    replay = FrameReplay(capacity, seed=0, verbose=False)
    record = {}
    _play(env, replay, 1200, np.random.default_rng(0), record)  # episodic life: many episode starts
    assert replay.pos[:replay.size].min() == 0
    idx = replay.sample_indices(256)
    batch = replay.sample(1)  # smoke: shapes/dtypes
    assert batch['obs'].shape == (1, 4, 84, 84) and batch['obs'].dtype.is_floating_point is False
    for i in idx:
        obs, a, r, nxt, term, write = record[int(i)]
        assert write, 'a skipped write was sampled'
        stack = replay.frames[replay.stack_slots(np.array([(i - 1) % capacity]))[0]]
        nstack = replay.frames[replay.stack_slots(np.array([i]))[0]]
        np.testing.assert_array_equal(stack, obs)
        np.testing.assert_array_equal(nstack, nxt)
        assert replay.act[i] == a and replay.rew[i] == r and replay.done[i] == float(term)


def test_million_transitions_fit_well_under_8_gib(capsys):
    replay = FrameReplay(1_000_000, seed=0)  # np.zeros is lazily committed: this allocates no RSS yet
    assert replay.nbytes < 7.0 * 2 ** 30
    assert 'GiB at capacity' in capsys.readouterr().out


def test_save_load_roundtrip(tmp_path):
    rng = np.random.default_rng(1)
    a = FrameReplay(50, seed=0, verbose=False)
    a.start_episode(rng.integers(0, 255, (4, 84, 84), dtype=np.uint8))
    for t in range(70):
        a.add(t % 3, 1.0, rng.integers(0, 255, (4, 84, 84), dtype=np.uint8), t % 17 == 16)
    a.save(tmp_path / 'replay.npz')
    b = FrameReplay(50, seed=5, verbose=False)
    b.load(tmp_path / 'replay.npz')
    x, y = a.sample(8), b.sample(8)
    for k in x:
        assert np.array_equal(x[k].numpy(), y[k].numpy())
