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


def _brute_n_step(replay, i, n, gamma):
    """The n-step target's pieces by walking the ring one slot at a time (the definition, unvectorised)."""
    ret, last, m = float(replay.rew[i]), i, 1
    if replay.done[i]:
        return ret, last, m
    for j in range(1, n):
        k = (i + j) % replay.capacity
        if k == replay.ptr or replay.pos[k] != replay.pos[i] + j:  # unwritten/oldest slot, or another episode
            break
        ret += gamma ** j * float(replay.rew[k])
        last, m = k, m + 1
        if replay.done[k]:
            break
    return ret, last, m


@pytest.mark.parametrize('capacity', [5000, 300])
def test_n_step_returns_match_the_definition(capacity):
    """Breakout with episodic life: many terminations; the 300-slot ring wraps. Rewards are made distinct so a
    wrong slot shows. Truncations (episode ends without done) must stop the sum too."""
    n, gamma = 3, 0.9
    prep = atari.default_preprocessing('BreakoutNoFrameskip-v4', {})
    env = atari.make_env('BreakoutNoFrameskip-v4', prep, training=True, seed=3)
    replay = FrameReplay(capacity, seed=0, verbose=False, n_step=n, gamma=gamma)
    record = {}
    _play(env, replay, 1200, np.random.default_rng(0), record)
    replay.rew[:] = np.arange(replay.capacity, dtype=np.float32) % 7 + 1
    replay.done[replay.pos == 40] = 0.0  # pretend a few episodes were cut at a time limit instead
    idx = replay.sample_indices(512)
    ret, last, m = replay.n_step_return(idx)
    saw = set()
    for i, r, l, k in zip(idx, ret, last, m):
        br, bl, bm = _brute_n_step(replay, int(i), n, gamma)
        assert (int(l), int(k)) == (bl, bm) and r == pytest.approx(br, rel=1e-6)
        saw.add(bm)
    assert saw == {1, 2, 3}  # full sums and sums cut by terminations/boundaries were both checked
    newest = np.array([(replay.ptr - 1) % replay.capacity])  # nothing written after it: a 1-step return
    assert replay.n_step_return(newest)[2][0] == 1
    batch = replay.sample(64)
    assert batch['discount'].dtype == batch['rew'].dtype
    d = batch['discount'].numpy()
    assert np.isclose(d[:, None], [0.9, 0.81, 0.729]).any(axis=1).all()
    # next_obs is the stack after the last summed step: it equals what the env returned there
    _, last, _ = replay.n_step_return(idx[:50])
    for l in last:
        np.testing.assert_array_equal(replay.frames[replay.stack_slots(np.array([l]))[0]], record[int(l)][3])


def test_n_step_one_is_the_plain_transition():
    rng = np.random.default_rng(2)
    a = FrameReplay(60, seed=0, verbose=False)
    b = FrameReplay(60, seed=0, verbose=False, n_step=1)
    first = rng.integers(0, 255, (4, 84, 84), dtype=np.uint8)
    for r in (a, b):
        r.start_episode(first)
    for t in range(40):
        nxt, rew, term = rng.integers(0, 255, (4, 84, 84), dtype=np.uint8), float(t % 5), t % 13 == 12
        for r in (a, b):
            r.add(t % 3, rew, nxt, term)
            if term:
                r.start_episode(nxt)
    x, y = a.sample(16), b.sample(16)
    assert 'discount' not in x and x.keys() == y.keys()
    for k in x:
        assert np.array_equal(x[k].numpy(), y[k].numpy())
    with pytest.raises(ValueError, match='n_step'):
        FrameReplay(60, n_step=0, verbose=False)
