"""Actors that read their own last commands: the observation extended by the last k actions.

A controller whose commands reach the robot a control period or two late is not looking at a Markov state:
what happens next depends on commands still on their way. Giving the actor the last k actions it commanded
restores the missing state for a delay of up to k steps (legged-robot policies read their last action for the
same reason). The actor's input is then

    [env observation, a(t-1), a(t-2), ..., a(t-k)]

each action in the actor's normalised units (-1..1 across each joint's action range, clipped there), zeros
before an episode's first command. The config key `action_history: k` turns it on in training
(policies.envs.ActionHistoryObservation, the outermost wrapper: it records what the agent commanded, before
any simulated delay); the manifest keeps k, and every consumer serves the actor through `RememberingActor`,
which keeps the same record of its own outputs, so `detctl eval`, the robustness matrix and policy_node build
the same input bytes from the same commands. The record is cleared at each episode start (`reset`);
policy_node clears it on activation and at each `episodes` summary of a simulator.
"""
import numpy as np


def normalise(action, low, high):
    """Env-unit action -> the actor's units, clipped to [-1, 1] (float64)."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    a = (np.asarray(action, dtype=np.float64) - (high + low) / 2) / ((high - low) / 2)
    return np.clip(a, -1.0, 1.0)


class History:
    """The last `steps` commands, newest first, as one float64 vector of steps x act_dim values."""

    def __init__(self, steps, low, high):
        if int(steps) != steps or steps < 1:
            raise ValueError('action_history counts control steps: an integer >= 1, not %r' % (steps,))
        self.steps = int(steps)
        self.low = np.asarray(low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(high, dtype=np.float64).reshape(-1)
        if self.low.shape != self.high.shape or not (np.isfinite(self.low).all() and np.isfinite(self.high).all()):
            raise ValueError('action_history needs finite action bounds, got low %s high %s' % (low, high))
        self.act_dim = self.low.size
        self.values = np.zeros(self.steps * self.act_dim)

    def reset(self):
        self.values[:] = 0.0

    def push(self, action):
        a = normalise(np.asarray(action).reshape(-1), self.low, self.high)
        self.values[self.act_dim:] = self.values[:-self.act_dim].copy()
        self.values[:self.act_dim] = a

    def continue_from(self, other):
        """Take over another record of the same actions (a reloaded actor keeps the commands already sent):
        as many of its newest entries as both hold; nothing where the action bounds differ."""
        same = other.act_dim == self.act_dim and np.array_equal(other.low, self.low)
        if same and np.array_equal(other.high, self.high):
            n = min(self.values.size, other.values.size)
            self.values[:] = 0.0
            self.values[:n] = other.values[:n]

    def extend(self, obs):
        """The actor's input: the observation (flattened) followed by the record."""
        return np.concatenate([np.asarray(obs, dtype=np.float64).reshape(-1), self.values])


def history_steps(manifest):
    """k of a checkpoint's manifest (0: the actor reads the env observation alone)."""
    k = (manifest or {}).get('action_history') or 0
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError('manifest action_history must be a count of control steps (0 or more), not %r' % (k,))
    return k


class RememberingActor:
    """An actor (DeterministicActor / OnnxActor interface) fed the env observation: it appends its record of
    its own last k outputs, and records each new output. `reset()` at every episode start."""

    def __init__(self, actor, steps, low, high):
        self.actor = actor
        self.history = History(steps, low, high)
        self.manifest = getattr(actor, 'manifest', {})
        self.action_spec = getattr(actor, 'action_spec', None)
        self.obs_dim = actor.obs_dim - self.history.values.size   # what the caller passes

    def reset(self):
        self.history.reset()

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float64).reshape(-1)
        if x.shape != (self.obs_dim,):
            raise ValueError('observation has shape %s, actor expects (%d,) (plus its %d remembered actions)'
                             % (np.shape(obs), self.obs_dim, self.history.steps))
        action = self.actor.act(self.history.extend(x))
        if np.isfinite(action).all():   # else the caller's fallback is the command sent (and recorded)
            self.history.push(action)
        return action

    def __getattr__(self, name):   # network, plan, path, ...: the wrapped actor's
        if name == 'actor':        # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.actor, name)


def with_memory(actor, manifest=None, steps=None):
    """`actor` as its checkpoint serves it: wrapped in a RememberingActor where the manifest (or `steps`)
    says it reads its last actions, else unchanged."""
    manifest = manifest if manifest is not None else getattr(actor, 'manifest', {})
    k = history_steps(manifest) if steps is None else int(steps)
    if k <= 0:
        return actor
    spec = (manifest or {}).get('action_spec') or getattr(actor, 'action_spec', None) or {}
    if spec.get('low') is None or spec.get('high') is None:
        raise ValueError('an actor with action_history needs action bounds in its action_spec')
    return RememberingActor(actor, k, spec['low'], spec['high'])
