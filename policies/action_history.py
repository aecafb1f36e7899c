"""Actors that read their own last commands, and optionally their last observations: the observation
extended by a record of the last k actions and the last m observations.

A controller whose commands reach the robot a control period or two late is not looking at a Markov state:
what happens next depends on commands still on their way. Giving the actor the last k actions it commanded
restores the missing state for a delay of up to k steps (legged-robot policies read their last action for the
same reason). When the delay itself varies (0 on one robot, 1 on another), the last observations tell the
actor which: the step from o(t-1) to o(t) shows whether a(t-1) or a(t-2) drove it. The actor's input is then

    [env observation o(t), a(t-1), ..., a(t-k), o(t-1), ..., o(t-m)]

each action in the actor's normalised units (-1..1 across each joint's action range, clipped there), each
past observation as the env gave it; zeros before an episode's first command and first observation. The
config keys `action_history: k` and `observation_history: m` turn it on in training
(policies.envs.MemoryObservation, the outermost wrapper: it records what the agent commanded, before any
simulated delay, and what it was shown); the manifest keeps k and m, and every consumer serves the actor
through `RememberingActor`, which keeps the same record of its own inputs and outputs, so `detctl eval`, the
robustness matrix and policy_node build the same input bytes from the same commands. The record is cleared
at each episode start (`reset`); policy_node clears it on activation and at each `episodes` summary of a
simulator.
"""
import numpy as np
import torch


def normalise(action, low, high):
    """Env-unit action -> the actor's units, clipped to [-1, 1] (float64)."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    a = (np.asarray(action, dtype=np.float64) - (high + low) / 2) / ((high - low) / 2)
    return np.clip(a, -1.0, 1.0)


class History:
    """The actor's record: its last `steps` commands, newest first, then its last `observations` observations
    of `obs_dim` values, newest first; one float64 vector of steps x act_dim + observations x obs_dim values."""

    def __init__(self, steps, low, high, observations=0, obs_dim=0):
        for key, n in (('action_history', steps), ('observation_history', observations)):
            if isinstance(n, bool) or int(n) != n or n < 0:
                raise ValueError('%s counts control steps: an integer >= 0, not %r' % (key, n))
        if steps < 1 and observations < 1:
            raise ValueError('action_history / observation_history: at least one must be >= 1')
        self.steps, self.observations, self.obs_dim = int(steps), int(observations), int(obs_dim)
        if self.observations and self.obs_dim < 1:
            raise ValueError('observation_history needs the observation size, got %r' % (obs_dim,))
        self.low = np.asarray(low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(high, dtype=np.float64).reshape(-1)
        if self.low.shape != self.high.shape or not (np.isfinite(self.low).all() and np.isfinite(self.high).all()):
            raise ValueError('action_history needs finite action bounds, got low %s high %s' % (low, high))
        self.act_dim = self.low.size
        self.n_actions = self.steps * self.act_dim   # values[:n_actions] the commands, then the observations
        self.values = np.zeros(self.n_actions + self.observations * self.obs_dim)
        self.shown = False   # this step's observation is recorded, its command not yet

    def reset(self):
        self.values[:] = 0.0
        self.shown = False

    def push(self, action):
        """Record a command sent (nothing to record for an actor that reads no commands)."""
        self.shown = False   # the step is complete
        if not self.steps:
            return
        a = normalise(np.asarray(action).reshape(-1), self.low, self.high)
        acts = self.values[:self.n_actions]
        acts[self.act_dim:] = acts[:-self.act_dim].copy()
        acts[:self.act_dim] = a

    def observe(self, obs):
        """Record an observation shown to the actor (after `extend` built its input from it)."""
        if not self.observations:
            return
        seen = self.values[self.n_actions:]
        seen[self.obs_dim:] = seen[:-self.obs_dim].copy()
        seen[:self.obs_dim] = np.asarray(obs, dtype=np.float64).reshape(-1)
        self.shown = True

    def hold(self):
        """A step the actor was shown nothing usable for: the newest observation is recorded again, so the
        record keeps one entry per control step, as in training."""
        if self.observations:
            self.observe(self.values[self.n_actions:self.n_actions + self.obs_dim].copy())

    def push_fallback(self, action):
        """A command the actor did not produce went out this step (a fallback): recorded as the step's
        command; where the actor was not shown this step's observation (the state was unusable), the newest
        one is held for it."""
        if not self.shown:
            self.hold()
        self.push(action)

    def continue_from(self, other, observations=True):
        """Take over another record of the same commands and observations (a reloaded actor keeps what was
        already sent and seen): as many of its newest entries of each as both hold; no commands where the
        action bounds differ, no observations where their sizes differ or `observations` is false (another
        layout); what `other` does not hold starts at zero, as at an episode start."""
        theirs = other.values.copy()
        self.values[:] = 0.0
        if other.act_dim == self.act_dim and np.array_equal(other.low, self.low) \
                and np.array_equal(other.high, self.high):
            n = min(self.n_actions, other.n_actions)
            self.values[:n] = theirs[:n]
        if observations and other.obs_dim == self.obs_dim:
            n = min(self.values.size - self.n_actions, theirs.size - other.n_actions)
            self.values[self.n_actions:self.n_actions + n] = theirs[other.n_actions:other.n_actions + n]
        self.shown = False

    def extend(self, obs):
        """The actor's input: the observation (flattened) followed by the record."""
        return np.concatenate([np.asarray(obs, dtype=np.float64).reshape(-1), self.values])

    def show(self, obs):
        """The actor's input for `obs` (`extend`), then `obs` recorded: the one order training and serving share."""
        inputs = self.extend(obs)
        self.observe(obs)
        return inputs


def widen_inputs(w, axis, act_dim, had, wants, obs_dim=0, seen=0, sees=0, then=0):
    """A weight whose input axis `axis` reads this module's layout for `had` past commands and `seen` past
    observations (of `obs_dim` values each), followed by `then` other values (a critic's scored action), widened
    to read `wants` and `sees`: zeros for the new inputs, so the layer computes what it did until training gives
    them a use (the network surgery that lets a trained policy take a new input)."""
    n = w.shape[axis]
    end = n - then                       # where the past observations end
    commands_end = end - seen * obs_dim  # where the past commands end
    shape = list(w.shape)

    def zeros(k):
        shape[axis] = k
        return w.new_zeros(shape)
    parts = [w.narrow(axis, 0, commands_end), zeros((wants - had) * act_dim),
             w.narrow(axis, commands_end, end - commands_end), zeros((sees - seen) * obs_dim),
             w.narrow(axis, end, then)]
    return torch.cat(parts, dim=axis)


def _count(manifest, key):
    n = (manifest or {}).get(key) or 0
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError('manifest %s must be a count of control steps (0 or more), not %r' % (key, n))
    return n


def history_steps(manifest):
    """k of a checkpoint's manifest: the past commands its actor reads (0: none)."""
    return _count(manifest, 'action_history')


def observation_steps(manifest):
    """m of a checkpoint's manifest: the past observations its actor reads (0: none)."""
    return _count(manifest, 'observation_history')


def remembered_values(manifest, act_dim, obs_dim):
    """How many values the actor reads after the observation (its record of commands and observations)."""
    return history_steps(manifest) * act_dim + observation_steps(manifest) * obs_dim


class RememberingActor:
    """An actor (DeterministicActor / OnnxActor interface) fed the env observation: it appends its record of
    its own last k outputs and last m inputs, and records each new one. `reset()` at every episode start."""

    def __init__(self, actor, steps, low, high, observations=0):
        self.actor = actor
        act_dim = np.asarray(low).size
        # the network reads obs_dim + k x act_dim + m x obs_dim values
        obs_dim, uneven = divmod(actor.obs_dim - int(steps) * act_dim, 1 + int(observations))
        if uneven or obs_dim < 1:
            raise ValueError('an actor reading %d values cannot read an observation, %d past commands of %d and '
                             '%d past observations' % (actor.obs_dim, steps, act_dim, observations))
        self.history = History(steps, low, high, observations, obs_dim)
        self.manifest = getattr(actor, 'manifest', {})
        self.action_spec = getattr(actor, 'action_spec', None)
        self.obs_dim = obs_dim   # what the caller passes

    def reset(self):
        self.history.reset()

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float64).reshape(-1)
        if x.shape != (self.obs_dim,):
            raise ValueError('observation has shape %s, actor expects (%d,) (plus its %d remembered actions and %d '
                             'observations)' % (np.shape(obs), self.obs_dim, self.history.steps,
                                                self.history.observations))
        action = self.actor.act(self.history.show(x))
        if np.shape(action) == (self.history.act_dim,) and np.isfinite(action).all():
            self.history.push(action)   # else the caller's fallback is the command sent (and recorded)
        return action

    def __getattr__(self, name):   # network, plan, path, ...: the wrapped actor's
        if name == 'actor':        # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.actor, name)


def with_memory(actor, manifest=None, steps=None, observations=None):
    """`actor` as its checkpoint serves it: wrapped in a RememberingActor where the manifest (or `steps` /
    `observations`) says it reads its last actions or observations, else unchanged."""
    manifest = manifest if manifest is not None else getattr(actor, 'manifest', {})
    k = history_steps(manifest) if steps is None else int(steps)
    m = observation_steps(manifest) if observations is None else int(observations)
    if k <= 0 and m <= 0:
        return actor
    spec = (manifest or {}).get('action_spec') or getattr(actor, 'action_spec', None) or {}
    if spec.get('low') is None or spec.get('high') is None:
        raise ValueError('an actor with action_history / observation_history needs action bounds in its '
                         'action_spec')
    return RememberingActor(actor, max(k, 0), spec['low'], spec['high'], observations=max(m, 0))
