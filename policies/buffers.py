"""Replay buffer for vector observations, preallocated in numpy; sampling is one fancy-index per field."""
import numpy as np
import torch

from policies import checkpoint as ckpt


class ReplayBuffer:
    FIELDS = ('obs', 'act', 'rew', 'next_obs', 'done')

    def __init__(self, capacity, obs_dim, act_dim, obs_dtype=np.float32, seed=0):
        self.capacity = int(capacity)
        self.obs = np.zeros((self.capacity, obs_dim), dtype=obs_dtype)
        self.next_obs = np.zeros((self.capacity, obs_dim), dtype=obs_dtype)
        self.act = np.zeros((self.capacity, act_dim), dtype=np.float32)
        self.rew = np.zeros((self.capacity,), dtype=np.float32)
        # done = terminated only: a time-limit truncation still bootstraps from next_obs.
        self.done = np.zeros((self.capacity,), dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def add(self, obs, act, rew, next_obs, terminated):
        i = self.pos
        self.obs[i] = obs
        self.act[i] = act
        self.rew[i] = rew
        self.next_obs[i] = next_obs
        self.done[i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, batch_size):
        return self.rng.integers(0, self.size, size=batch_size)

    def sample(self, batch_size):
        """-> dict of torch tensors (views over freshly gathered numpy arrays, no extra copy)."""
        idx = self.sample_indices(batch_size)
        return {k: torch.from_numpy(getattr(self, k)[idx]) for k in self.FIELDS}

    def __len__(self):
        return self.size

    # Resume support: plain arrays, written with np.savez (loaded with allow_pickle=False).
    def state_arrays(self):
        n = self.size
        out = {k: getattr(self, k)[:n] if n < self.capacity else getattr(self, k) for k in self.FIELDS}
        out['meta'] = np.array([self.pos, self.size, self.capacity], dtype=np.int64)
        out['rng'] = ckpt.json_array(self.rng.bit_generator.state)
        return out

    def save(self, path):
        with open(path, 'wb') as f:
            np.savez(f, **self.state_arrays())

    def load(self, path):
        with np.load(path, allow_pickle=False) as z:
            pos, size, capacity = (int(x) for x in z['meta'])
            if size > self.capacity:
                raise ValueError('%s: replay holds %d transitions, above the configured capacity %d (loading it '
                                 'would drop some)' % (path, size, self.capacity))
            # another capacity (a run resumed with more total_steps, which caps it): the saved transitions are
            # laid out oldest first and this buffer goes on filling after them
            resize = capacity != self.capacity
            for k in self.FIELDS:
                arr = z[k]
                dst = getattr(self, k)
                if arr.shape[1:] != dst.shape[1:]:
                    raise ValueError('%s: replay field %s has shape %s, expected (*, %s)' % (
                        path, k, arr.shape, dst.shape[1:]))
                if resize and size == capacity:  # a wrapped ring: its oldest entry is at pos
                    dst[:size - pos] = arr[pos:]
                    dst[size - pos:size] = arr[:pos]
                else:
                    dst[:len(arr)] = arr
            self.pos, self.size = ((size % self.capacity), size) if resize else (pos, size)
            self.rng.bit_generator.state = ckpt.array_json(z['rng'])
