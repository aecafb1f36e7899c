"""LAP: loss-adjusted prioritised replay (Fujimoto et al. 2020), as TD7 uses it.

    priority_i = max(|delta_i|, min_priority) ** alpha          delta_i: the larger of the twin TD errors
    P(i)       = priority_i / sum_j priority_j
    loss(x)    = 0.5 x^2            if x < min_priority          (per twin, summed over twins, mean over batch)
                 min_priority * x   otherwise

New transitions enter at the largest priority seen since the last target refresh (`reset_max_priority`), so
each is drawn at least about as often as the most surprising old one.

Draws go through a sum-tree (O(log n) per draw and per priority write), not a cumulative sum over the whole
buffer per batch, which at 1M entries would cost more than the update it feeds.
"""
import numpy as np
import torch

from policies.buffers import ReplayBuffer


def lap_priority(td_abs, min_priority, alpha):
    """|delta| of shape (batch, twins) -> per-transition priority max(max_twin |delta|, min_priority) ** alpha."""
    return td_abs.max(dim=1).values.clamp(min=min_priority).pow(alpha)


def lap_huber(td_abs, min_priority):
    """The LAP loss of |delta| (batch, twins): quadratic below min_priority, linear above, summed over twins."""
    return torch.where(td_abs < min_priority, 0.5 * td_abs.pow(2), min_priority * td_abs).sum(dim=1).mean()


class SumTree:
    """Priorities in the leaves of a complete binary tree whose inner nodes hold the sums of their children.

    Leaves start at `self.base`; node k has children 2k and 2k+1 and the total lives in node 1. Draws and writes
    are vectorised over a batch: one numpy operation per tree level."""

    def __init__(self, capacity):
        self.capacity = int(capacity)
        self.base = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.base.bit_length() - 1
        self.nodes = np.zeros(2 * self.base, dtype=np.float64)

    @property
    def total(self):
        return float(self.nodes[1])

    def leaves(self, n=None):
        return self.nodes[self.base:self.base + (self.capacity if n is None else n)]

    def set(self, indices, priorities):
        """Write priorities at leaf `indices` (repeats: the last write wins) and refresh their ancestors."""
        k = np.asarray(indices, dtype=np.int64) + self.base
        self.nodes[k] = priorities
        for _ in range(self.depth):
            k = k >> 1
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1]

    def find(self, values):
        """Leaf index for each value in [0, total): the i with cumsum(p)[i-1] <= v < cumsum(p)[i]."""
        v = np.array(values, dtype=np.float64)
        k = np.ones(v.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = self.nodes[2 * k]
            right = v >= left
            v -= left * right
            k = 2 * k + right
        return k - self.base

    def load_leaves(self, priorities):
        """Rebuild the whole tree from leaf priorities (resume)."""
        self.nodes[:] = 0.0
        self.nodes[self.base:self.base + len(priorities)] = priorities
        for level in range(self.depth - 1, -1, -1):
            lo, hi = 1 << level, 2 << level
            self.nodes[lo:hi] = self.nodes[2 * lo:2 * hi:2] + self.nodes[2 * lo + 1:2 * hi:2]


class LAPReplay(ReplayBuffer):
    """Replay buffer whose draws follow LAP priorities (`prioritized=False`: uniform, as ReplayBuffer)."""

    def __init__(self, capacity, obs_dim, act_dim, seed=0, prioritized=True):
        super().__init__(capacity, obs_dim, act_dim, seed=seed)
        self.prioritized = bool(prioritized)
        self.tree = SumTree(self.capacity)
        self.max_priority = 1.0
        self.last_indices = None

    def add(self, obs, act, rew, next_obs, terminated):
        i = self.pos
        super().add(obs, act, rew, next_obs, terminated)
        if self.prioritized:
            self.tree.set([i], [self.max_priority])

    def sample_indices(self, batch_size):
        if not self.prioritized:
            return super().sample_indices(batch_size)
        values = self.rng.random(batch_size) * self.tree.total
        # rounding in the inner sums can push a draw just past the last filled leaf
        return np.minimum(self.tree.find(values), self.size - 1)

    def sample(self, batch_size):
        self.last_indices = self.sample_indices(batch_size)
        return {k: torch.from_numpy(getattr(self, k)[self.last_indices]) for k in self.FIELDS}

    def update_priority(self, priorities):
        """New priorities (torch or numpy, one per transition of the last sample)."""
        if not self.prioritized:
            return
        p = priorities.detach().double().numpy() if torch.is_tensor(priorities) else np.asarray(priorities, float)
        self.tree.set(self.last_indices, p)
        self.max_priority = max(float(p.max()), self.max_priority)

    def reset_max_priority(self):
        if self.prioritized and self.size:
            self.max_priority = float(self.tree.leaves(self.size).max())

    def state_arrays(self):
        out = super().state_arrays()
        out['priority'] = self.tree.leaves(self.size).copy()
        out['max_priority'] = np.array([self.max_priority], dtype=np.float64)
        return out

    def load(self, path):
        super().load(path)
        with np.load(path, allow_pickle=False) as z:
            if 'priority' not in z.files:
                raise ValueError('%s: replay has no LAP priorities (saved by another algorithm?)' % path)
            priority, self.max_priority = z['priority'], float(z['max_priority'][0])
            pos, size, capacity = (int(x) for x in z['meta'])
        if len(priority) != size:
            raise ValueError('%s: %d priorities for %d transitions' % (path, len(priority), size))
        if capacity != self.capacity and size == capacity:  # ReplayBuffer.load laid the wrapped ring oldest first
            priority = np.concatenate([priority[pos:], priority[:pos]])
        self.tree.load_leaves(priority)
