"""Learning DDPG/TD3 from transition streams rather than from an env loop. No ROS here.

`OnlineLearner` is what trainer_node and `detctl train --from-bag` drive: it checks each transition against
the env's spaces, keeps per-source accounting from the stream's own counters (the bridge numbers every
transition with `index`, so a jump is a gap), fills the replay buffer, schedules updates at a fixed
update-to-data ratio after a warm-up, and writes two kinds of checkpoint, both in the offline format
(policies/ddpg.py `save`, so policy_node and `detctl eval` load either):

- actor checkpoints (`save_actor`): weights + optimiser state, no replay; cheap, written every K updates;
- the learner state (`persist` / `restore`): the same plus the replay contents and `online_state.json`
  (per-source counters, rejection counts, episode returns), for resuming after a crash.

The transition dict is what detctl_ros.transition_msg.unpack_transition returns: obs, action, reward,
next_obs, terminated, truncated, episode, step, index, stamp_ns.
"""
import collections
import json
import os
import shutil

import numpy as np
import torch

from policies import checkpoint as ckpt
from policies import ddpg
from policies.buffers import ReplayBuffer
from policies.config import ConfigError
from policies.cpu import set_training_threads
from policies.envs import env_spec_for, make_env

ONLINE_STATE = 'online_state.json'
# every reason a transition can be refused (the names are the counter names on /diagnostics)
REJECT_REASONS = ('malformed', 'wrong_size', 'non_finite', 'action_out_of_range', 'duplicate')
ACTION_TOLERANCE = 1e-6  # the bridge reports the clamped ctrl; anything beyond the box (+ rounding) is foreign


class SourceStats:
    """Accounting of one stream, from its own counters. `index` counts the bridge's transitions over all
    episodes, so after the first one we know how many it has published: published = index + 1. What went by
    before the first transition we received from a bridge session (the bridge stepped before it discovered
    us) is `before_join`, not `missing`: `missing` is only what the stream skipped once we were in it."""

    def __init__(self, returns_kept=20):
        self.received = 0          # accepted into replay
        self.published = 0         # the bridge's count as the stream tells it (last index + 1)
        self.next_index = None     # index we expect next
        self.missing = 0           # transitions the stream skipped over after we joined it (lost)
        self.before_join = 0       # transitions a bridge session produced before the first we received
        self.gaps = 0              # how many jumps
        self.restarts = 0          # a new bridge session (new `session` id, or index back to 0 without ids)
        self.session = None        # the current bridge session's id (0: the stream carries none)
        self.base = 0              # transitions published by earlier processes of the bridge (before restarts)
        self.episodes = 0
        self.ep_return = 0.0
        self.returns = collections.deque(maxlen=returns_kept)

    def _restarted(self, index, session):
        """Is this transition the first of a new bridge session? By its id where the stream has them; a
        stream without ids (old bags) can only show it by the index going back to 0."""
        if self.next_index is None:
            return False
        if session and self.session:
            return session != self.session
        return index == 0 and self.next_index > 0

    def check_index(self, index, session=0):
        """'duplicate' if this index was already taken (and it is not a bridge restart), else None."""
        if self.next_index is not None and index < self.next_index and not self._restarted(index, session):
            return 'duplicate'
        return None

    def take(self, tr):
        index, session = tr['index'], tr.get('session', 0)
        if self._restarted(index, session):
            self.restarts += 1          # a new bridge session numbers from 0 again
            self.base += self.next_index
            self.next_index = None
        self.session = session
        if self.next_index is None:     # our first transition of this bridge session
            self.before_join += index
        elif index > self.next_index:   # jumped: published while we were listening, never received
            self.gaps += 1
            self.missing += index - self.next_index
        self.next_index = index + 1
        self.published = self.base + index + 1
        self.received += 1
        self.ep_return += tr['reward']
        if tr['terminated'] or tr['truncated']:
            self.episodes += 1
            self.returns.append(self.ep_return)
            self.ep_return = 0.0

    def state(self):
        out = {k: getattr(self, k) for k in ('received', 'published', 'next_index', 'missing', 'before_join', 'gaps',
                                             'restarts', 'session', 'base', 'episodes', 'ep_return')}
        out['returns'] = list(self.returns)
        return out

    def load(self, d):
        for k, v in d.items():
            if k == 'returns':
                self.returns.extend(v)
            else:
                setattr(self, k, v)


def env_shapes(env_id, env_kwargs=None):
    """(obs_dim, act_dim, low, high, spec) of a Gymnasium env, for building networks and manifests."""
    env = make_env(env_id, env_kwargs)
    try:
        spec = env_spec_for(env_id, env_kwargs, env)
        obs_dim = int(np.prod(env.observation_space.shape))
        act_dim = int(np.prod(env.action_space.shape))
        low = env.action_space.low.astype(np.float64)
        high = env.action_space.high.astype(np.float64)
    finally:
        env.close()
    return obs_dim, act_dim, low, high, spec


class OnlineLearner:
    """Replay + DDPG/TD3 agent + accounting. Not thread-safe: one thread calls insert/update/persist."""

    def __init__(self, cfg, utd=None):
        for key, what in (('action_history', "actor's last actions"), ('observation_history', 'past observations')):
            if cfg.get(key):
                raise ConfigError('%s: %r: transitions from topics carry the observation alone, not the %s; train '
                                  'such an actor offline (detctl train)' % (key, cfg[key], what))
        if cfg.get('init_from'):
            raise ConfigError('init_from: %r: a learner fed from topics starts from a checkpoint with --resume (its '
                              'own run); init_from is for detctl train on an env' % cfg['init_from'])
        if cfg.get('actor_anchor'):
            raise ConfigError('actor_anchor: %r anchors a fine-tune to the actor init_from starts it from, which a '
                              'learner fed from topics does not take' % cfg['actor_anchor'])
        set_training_threads(cfg['threads'])
        self.cfg = cfg
        seed = int(cfg['seed'])
        self.obs_dim, self.act_dim, self.low, self.high, self.spec = env_shapes(cfg['env_id'], cfg['env_kwargs'])
        torch.manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)  # kept for the checkpoint format (save() stores it)
        self.agent = ddpg.DDPG(self.obs_dim, self.act_dim, self.low, self.high, cfg)
        self.buffer = ReplayBuffer(cfg['buffer_size'], self.obs_dim, self.act_dim, seed=seed + 1)
        # update-to-data ratio: the offline loop's gradient_steps per train_every env steps
        self.utd = float(utd) if utd is not None else cfg['gradient_steps'] / cfg['train_every']
        self.learning_starts = int(cfg['learning_starts'])
        self.sources = collections.defaultdict(SourceStats)
        self.rejected = collections.Counter({r: 0 for r in REJECT_REASONS})
        self.inserted = 0

    # ---- data in ----
    def check(self, source, tr):
        """Why transition `tr` must not enter replay (a REJECT_REASONS name + detail), or (None, None)."""
        sizes = (len(tr['obs']), len(tr['action']), len(tr['next_obs']))
        if sizes != (self.obs_dim, self.act_dim, self.obs_dim):
            return 'wrong_size', ('obs/action/next_obs sizes %s, this learner (%s) wants %s' % (
                sizes, self.cfg['env_id'], (self.obs_dim, self.act_dim, self.obs_dim)))
        if not (np.isfinite(tr['obs']).all() and np.isfinite(tr['next_obs']).all()
                and np.isfinite(tr['action']).all() and np.isfinite(tr['reward'])):
            return 'non_finite', 'NaN or Inf in obs, action, reward or next_obs'
        a = np.asarray(tr['action'])
        if np.any(a < self.low - ACTION_TOLERANCE) or np.any(a > self.high + ACTION_TOLERANCE):
            return 'action_out_of_range', 'action %s outside [%s, %s]' % (a, self.low, self.high)
        if self.sources[source].check_index(tr['index'], tr.get('session', 0)) is not None:
            return 'duplicate', 'index %d already taken (expected %d)' % (tr['index'], self.sources[source].next_index)
        return None, None

    def reject(self, reason):
        self.rejected[reason] += 1

    def insert(self, source, tr):
        """Append a checked transition. done = terminated only: a truncation still bootstraps."""
        self.buffer.add(tr['obs'], tr['action'], tr['reward'], tr['next_obs'], tr['terminated'])
        self.sources[source].take(tr)
        self.inserted += 1

    def offer(self, source, tr):
        """check + insert in one call -> the reject reason or None (for single-threaded callers)."""
        reason, _ = self.check(source, tr)
        if reason:
            self.reject(reason)
            return reason
        self.insert(source, tr)
        return None

    # ---- learning ----
    @property
    def updates(self):
        return self.agent.critic_updates

    def updates_due(self, pending=None):
        """Updates owed at the configured ratio once replay holds learning_starts transitions. `pending`: a
        callable -> how many transitions were received but not inserted yet, counted as if they were (what
        pacing must see). It is called after the inserted count is read, so a transition the learner thread
        inserts meanwhile is missed once (the next call sees it) rather than counted twice."""
        inserted, size = self.inserted, len(self.buffer)
        if pending is not None:
            queued = pending()
            inserted, size = inserted + queued, size + queued
        if inserted < max(self.learning_starts, 1) or size < self.cfg['batch_size']:
            return 0
        return max(0, int((inserted - self.learning_starts) * self.utd) - self.updates)

    def update(self):
        self.agent.update(self.buffer.sample(self.cfg['batch_size']))

    def losses(self):
        return self.agent.losses() if self.agent.last else {}

    def episodes(self):
        return sum(s.episodes for s in self.sources.values())

    # ---- checkpoints ----
    def online_state(self):
        return {'inserted': self.inserted, 'rejected': dict(self.rejected), 'utd': self.utd,
                'sources': {k: v.state() for k, v in self.sources.items()}}

    def save_actor(self, path, eval_result=None):
        """A servable checkpoint (same format as offline training), without the replay."""
        return ddpg.save(path, self.agent, self.cfg, self.spec, self.inserted, self.episodes(), self.np_rng, None,
                         None, eval_result)

    def persist(self, path):
        """Everything needed to resume: networks, optimisers, RNGs, counters, replay. Atomic."""
        state = json.dumps(self.online_state()).encode()
        return ddpg.save(path, self.agent, self.cfg, self.spec, self.inserted, self.episodes(), self.np_rng, None,
                         self.buffer, None, extra_files={ONLINE_STATE: state})

    def restore(self, path):
        """Resume from a `persist` directory (raises CheckpointError/ValueError if it does not fit)."""
        manifest = ckpt.load_manifest(path)
        if manifest.get('env_id') != self.cfg['env_id'] or manifest.get('algo') != self.cfg['algo']:
            raise ckpt.CheckpointError('%s holds %s on %s, this trainer runs %s on %s' % (
                path, manifest.get('algo'), manifest.get('env_id'), self.cfg['algo'], self.cfg['env_id']))
        _, st = ddpg.restore(path, self.agent, self.buffer)
        self.np_rng.bit_generator.state = ckpt.tensor_json(st['numpy_rng'])
        with open(ckpt.check_file(path, ONLINE_STATE, manifest)) as f:
            state = json.load(f)
        self.inserted = int(state['inserted'])
        self.rejected.update({k: int(v) for k, v in state['rejected'].items()})
        for name, d in state['sources'].items():
            self.sources[name].load(d)
        return state


def keep_newest(folder, prefix, keep):
    """Delete all but the `keep` newest `prefix`* checkpoint directories in `folder`. Newest = last written
    (then by name), so a fresh run in an old run_dir never deletes its own new checkpoints first."""
    if keep <= 0 or not os.path.isdir(folder):
        return
    names = sorted((n for n in os.listdir(folder) if n.startswith(prefix) and not n.startswith('.')),
                   key=lambda n: (os.path.getmtime(os.path.join(folder, n)), n))
    for n in names[:-keep]:
        shutil.rmtree(os.path.join(folder, n), ignore_errors=True)


def train_offline(cfg, transitions, updates, out_dir, log=print):
    """Fill replay from an iterable of (source, transition) and run `updates` updates -> checkpoint path.

    Used by `detctl train --from-bag`; the result is a normal checkpoint (`out_dir`/final) plus the
    learner state (`out_dir`/learner) so it can be resumed or fine-tuned online by trainer_node."""
    learner = OnlineLearner(cfg)
    for source, tr in transitions:
        learner.offer(source, tr)
    n = len(learner.buffer)
    if n < cfg['batch_size']:
        raise ValueError('only %d usable transitions (rejected: %s); need at least batch_size=%d' % (
            n, {k: v for k, v in learner.rejected.items() if v}, cfg['batch_size']))
    log('[detctl] replay filled with %d transitions from %d source(s); rejected %s' % (
        n, len(learner.sources), {k: v for k, v in learner.rejected.items() if v} or 'none'))
    for i in range(int(updates)):
        learner.update()
        if (i + 1) % max(1, int(cfg['log_every'])) == 0:
            log('[detctl] update %d/%d %s' % (i + 1, updates, {k: round(v, 4) for k, v in learner.losses().items()}))
    learner.persist(os.path.join(out_dir, 'learner'))
    return learner.save_actor(os.path.join(out_dir, 'final'))
