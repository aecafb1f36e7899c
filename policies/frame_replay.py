"""Replay for stacked Atari frames that stores each 84x84 uint8 frame once and rebuilds stacks by index.

A naive buffer keeps obs and next_obs stacks: 2 x 4 x 84 x 84 = 56 KB per transition, 56 GB for 10^6.
Here the ring holds one frame per slot (7 KB): an episode is written as its reset frame followed by the
newest frame of each next observation, so slot k is the transition (stack ending at k-1, a_k, r_k, stack
ending at k). Frames before an episode's first are padded with that first frame, exactly as Gymnasium's
FrameStackObservation pads after reset, so rebuilt stacks equal what the agent saw. 10^6 slots = 6.6 GiB.

Sampling returns the same dict of tensors as policies.buffers.ReplayBuffer (obs, act, rew, next_obs, done).
With `n_step` > 1 (Sutton 1988; Rainbow's n = 3) `rew` is the discounted sum of up to n rewards, `next_obs` the
observation after the last of them, `done` whether that one terminated, and `discount` = gamma^m for the m
rewards summed: an n-step return is cut short at a termination, an episode boundary (a time-limit truncation
bootstraps from its last observation) and the newest stored step.
"""

import numpy as np
import torch

from policies import checkpoint as ckpt


class FrameReplay:
    FIELDS = ('frames', 'act', 'rew', 'done', 'pos', 'sampleable')

    def __init__(self, capacity, frame_shape=(84, 84), stack=4, seed=0, verbose=True, n_step=1, gamma=0.99):
        if int(n_step) < 1:
            raise ValueError('FrameReplay n_step must be >= 1, got %r' % (n_step,))
        self.n_step, self.gamma = int(n_step), float(gamma)
        if capacity <= stack + 1:
            raise ValueError('FrameReplay capacity %d must exceed the stack size %d + 1' % (capacity, stack))
        self.capacity = int(capacity)
        self.stack = int(stack)
        self.frames = np.zeros((self.capacity, *frame_shape), dtype=np.uint8)
        self.act = np.zeros(self.capacity, dtype=np.int64)
        self.rew = np.zeros(self.capacity, dtype=np.float32)
        self.done = np.zeros(self.capacity, dtype=np.float32)  # terminated only; truncation bootstraps
        self.pos = np.zeros(self.capacity, dtype=np.int32)  # index within its episode (0 = reset frame)
        self.sampleable = np.zeros(self.capacity, dtype=bool)  # False: reset frames, skipped writes
        self.ptr = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)
        self._episode_pos = -1
        self._j = np.arange(self.stack)
        if verbose:
            print('[frame_replay] %d slots x %s uint8 frames, stack %d: %.2f GiB at capacity (%.0f bytes/transition; '
                  'pages are committed as it fills)'
                  % (self.capacity, 'x'.join(map(str, frame_shape)), self.stack, self.nbytes / 2 ** 30,
                     self.nbytes / self.capacity), flush=True)

    @property
    def nbytes(self):
        return sum(getattr(self, k).nbytes for k in self.FIELDS)

    def __len__(self):
        return int(self.sampleable[:self.size].sum())

    def _write(self, frame, act, rew, done, sampleable):
        i = self.ptr
        self.frames[i] = frame
        self.act[i] = act
        self.rew[i] = rew
        self.done[i] = done
        self.pos[i] = self._episode_pos
        self.sampleable[i] = sampleable
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def start_episode(self, obs):
        """obs: the (stack, H, W) observation returned by reset(); stores its newest frame."""
        self._episode_pos = 0
        self._write(obs[-1], 0, 0.0, 0.0, False)

    def add(self, act, rew, next_obs, terminated, write=True):
        """One step after start_episode: stores next_obs's newest frame. write=False keeps the frame (later
        stacks need it) but never samples this transition (the seed's random write-to-buffer option)."""
        if self._episode_pos < 0:
            raise RuntimeError('FrameReplay.add before start_episode')
        self._episode_pos += 1
        self._write(next_obs[-1], act, rew, float(terminated), bool(write))

    def _valid(self, idx):
        ok = self.sampleable[idx]
        if self.size == self.capacity:
            # Slots just after ptr are the oldest: their stacks may reach back into overwritten (newer) frames.
            age = (idx - self.ptr) % self.capacity
            ok &= age >= np.minimum(self.pos[idx], self.stack)
        return ok

    def sample_indices(self, batch_size):
        if not self.sampleable.any():
            raise ValueError('FrameReplay.sample on an empty buffer')
        idx = self.rng.integers(0, self.size, size=batch_size)
        bad = ~self._valid(idx)
        while bad.any():  # rejection sampling: invalid slots are a tiny fraction (one per episode + 4)
            idx[bad] = self.rng.integers(0, self.size, size=int(bad.sum()))
            bad = ~self._valid(idx)
        return idx

    def stack_slots(self, idx):
        """(B, stack) slot indices of the stacks ending at slots idx, padded at episode starts."""
        back = np.minimum(self.stack - 1 - self._j[None, :], self.pos[idx][:, None])
        return (idx[:, None] - back) % self.capacity

    def n_step_return(self, idx):
        """-> (reward sum, last slot, steps m) of the up-to-n-step returns starting at slots idx."""
        ret = self.rew[idx].astype(np.float64)
        last = idx.copy()
        m = np.ones(len(idx), dtype=np.int64)
        going = self.done[idx] == 0
        newer = (self.ptr - 1 - idx) % self.capacity  # slots written after idx (the ring's newest is ptr - 1)
        for j in range(1, self.n_step):
            nxt = (idx + j) % self.capacity
            # same episode: positions count up by one from its reset frame (a new episode restarts at 0)
            going &= (j <= newer) & (self.pos[nxt] == self.pos[idx] + j)
            ret += np.where(going, self.gamma ** j * self.rew[nxt], 0.0)
            last = np.where(going, nxt, last)
            m += going
            going &= self.done[nxt] == 0
        return ret.astype(np.float32), last, m

    def sample(self, batch_size):
        idx = self.sample_indices(batch_size)
        prev = (idx - 1) % self.capacity
        batch = {'obs': torch.from_numpy(self.frames[self.stack_slots(prev)]), 'act': torch.from_numpy(self.act[idx])}
        if self.n_step == 1:
            last, rew = idx, self.rew[idx]
        else:
            rew, last, m = self.n_step_return(idx)
            batch['discount'] = torch.from_numpy((self.gamma ** m).astype(np.float32))
        batch.update(rew=torch.from_numpy(rew), next_obs=torch.from_numpy(self.frames[self.stack_slots(last)]),
                     done=torch.from_numpy(self.done[last]))
        return batch

    # Resume support: plain arrays via np.savez, read back with allow_pickle=False.
    def save(self, path):
        n = self.size
        arrays = {k: getattr(self, k)[:n] for k in self.FIELDS}
        arrays['meta'] = np.array([self.ptr, self.size, self.capacity, self.stack, self._episode_pos], dtype=np.int64)
        arrays['rng'] = ckpt.json_array(self.rng.bit_generator.state)
        with open(path, 'wb') as f:
            np.savez(f, **arrays)

    def load(self, path):
        with np.load(path, allow_pickle=False) as z:
            ptr, size, capacity, stack, episode_pos = (int(x) for x in z['meta'])
            if (capacity, stack) != (self.capacity, self.stack):
                raise ValueError('%s: replay capacity/stack %d/%d differ from configured %d/%d' % (
                    path, capacity, stack, self.capacity, self.stack))
            for k in self.FIELDS:
                arr = z[k]
                if arr.shape[1:] != getattr(self, k).shape[1:] or len(arr) != size:
                    raise ValueError('%s: replay field %s has shape %s' % (path, k, arr.shape))
                getattr(self, k)[:size] = arr
            self.ptr, self.size, self._episode_pos = ptr, size, episode_pos
            self.rng.bit_generator.state = ckpt.array_json(z['rng'])
