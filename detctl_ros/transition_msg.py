"""The bridge's data streams as std_msgs/Float64MultiArray with labelled, self-describing layouts:
`transitions` (below) and `observation_extras` (further down).

transitions: one message per control step. `layout.dim` lists the segments laid end to end in `data`, each as
(label, size, stride=size), in this order:

    obs[n] action[m] reward[1] next_obs[n] terminated[1] truncated[1] episode[1] step[1] index[1] stamp_ns[1]
    session[1]

- `action` is what the bridge actually applied, in MuJoCo ctrl units (= the Gymnasium action space),
  after the effort -> ctrl conversion and clamping.
- `terminated` / `truncated` are 0.0 or 1.0 (Gymnasium's meaning), `episode` the bridge's episode count,
  `step` the step within the episode, `index` the bridge's transition counter over all episodes (a consumer
  sees a gap as a jump in it), `stamp_ns` the sim time of next_obs in nanoseconds (exact in float64),
  `session` a random integer in [1, 2**48) drawn when the bridge process starts, so a consumer tells a
  restarted bridge (whose index starts again) from an old message whatever index it first receives.
  Messages without the `session` segment (bags recorded before it) still unpack, with session 0 (unknown).

`ros2 topic echo` shows the labels and sizes, so a consumer needs no side knowledge; `unpack_transition`
checks the labels and sizes and raises TransitionError (with what is wrong) for anything malformed.
"""
from __future__ import annotations

import array
import os
import secrets

import numpy as np
from diagnostic_msgs.msg import KeyValue
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

FIELDS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated', 'episode', 'step', 'index',
          'stamp_ns', 'session')
LEGACY_FIELDS = FIELDS[:-1]     # before `session` was added
SCALARS = FIELDS[2:3] + FIELDS[4:]
SESSION_BITS = 48               # float64 holds it exactly


def new_session() -> int:
    """A bridge session id: random, non-zero (0 means unknown)."""
    return 1 + secrets.randbelow(2 ** SESSION_BITS - 1)


# transitions_ack, both ends (acknowledgements only move a count forward: the latest few are enough)
ACK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)


class TransitionError(ValueError):
    """A message that is not a well-formed transition."""


def segment_sizes(obs_dim: int, act_dim: int):
    return [obs_dim, act_dim, 1, obs_dim, 1, 1, 1, 1, 1, 1, 1]


def _segments(labels, sizes) -> MultiArrayLayout:
    return MultiArrayLayout(dim=[MultiArrayDimension(label=f, size=s, stride=s) for f, s in zip(labels, sizes)],
                            data_offset=0)


def make_layout(obs_dim: int, act_dim: int) -> MultiArrayLayout:
    return _segments(FIELDS, segment_sizes(obs_dim, act_dim))


def make_transition_msg(obs_dim: int, act_dim: int) -> Float64MultiArray:
    """A message with the layout filled in once; `pack_into` then only replaces `data` per step."""
    msg = Float64MultiArray()
    msg.layout = make_layout(obs_dim, act_dim)
    return msg


def pack_into(msg, obs, action, reward, next_obs, terminated, truncated, episode, step, index, stamp_ns, session=0):
    buf = np.concatenate([obs, action, (reward,), next_obs,
                          (float(terminated), float(truncated), episode, step, index, stamp_ns, session)])
    msg.data = array.array('d', buf.astype(np.float64, copy=False).tobytes())
    return msg


def pack_transition(obs, action, reward, next_obs, terminated, truncated, episode, step, index, stamp_ns=0,
                    session=0):
    obs = np.asarray(obs, dtype=np.float64)
    action = np.asarray(action, dtype=np.float64)
    msg = make_transition_msg(len(obs), len(action))
    return pack_into(msg, obs, action, reward, next_obs, terminated, truncated, episode, step, index, stamp_ns,
                     session)


def unpack_transition(msg) -> dict:
    """Float64MultiArray -> dict of numpy arrays / Python scalars; TransitionError if malformed."""
    labels = tuple(d.label for d in msg.layout.dim)
    if labels not in (FIELDS, LEGACY_FIELDS):
        raise TransitionError(f'transition layout labels {list(labels)} != {list(FIELDS)}')
    sizes = [int(d.size) for d in msg.layout.dim]
    if sizes[1] < 1 or sizes[0] < 1 or sizes[0] != sizes[3] or any(s != 1 for s in sizes[4:] + sizes[2:3]):
        raise TransitionError(f'transition segment sizes {dict(zip(FIELDS, sizes))} are inconsistent')
    data = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) else np.asarray(
        msg.data, dtype=np.float64)
    off = int(msg.layout.data_offset)
    if len(data) != off + sum(sizes):
        raise TransitionError(f'transition data has {len(data)} values, layout says {off + sum(sizes)}')
    out = {'session': np.zeros(1)}
    for f, s in zip(labels, sizes):
        out[f] = data[off:off + s]
        off += s
    for f in SCALARS:
        out[f] = float(out[f][0])
    for f in ('terminated', 'truncated'):
        if out[f] not in (0.0, 1.0):
            raise TransitionError(f'transition {f} is {out[f]}, want 0 or 1')
        out[f] = out[f] == 1.0
    for f in ('episode', 'step', 'index', 'stamp_ns', 'session'):
        v = out[f]
        if not (np.isfinite(v) and v == int(v) and v >= 0):
            raise TransitionError(f'transition {f} is {v}, want a non-negative integer')
        out[f] = int(v)
    if not (np.all(np.isfinite(out['obs'])) and np.all(np.isfinite(out['next_obs']))
            and np.all(np.isfinite(out['action'])) and np.isfinite(out['reward'])):
        raise TransitionError('transition contains NaN or Inf')
    return out


# ------------------------------------------------------------------------------ observation_extras
# The observation elements no joint_states/odom field carries (Humanoid's com inertia and velocity, contact
# forces; `source: extra` in the env spec), published by sim_bridge per state with that state's stamp so a
# policy serving an actor trained on the full Gymnasium observation can pair them: `extras[n] stamp_ns[1]`
# (float64 holds a stamp exactly up to 2**53 ns, 104 days of sim time).
EXTRAS_FIELDS = ('extras', 'stamp_ns')


def make_extras_msg(n: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout = _segments(EXTRAS_FIELDS, (n, 1))
    return msg


def pack_extras_into(msg, values, stamp_ns: int):
    buf = np.empty(len(values) + 1)
    buf[:-1] = values
    buf[-1] = stamp_ns
    msg.data = array.array('d', buf.tobytes())
    return msg


def unpack_extras(msg):
    """Float64MultiArray -> (values float64 array, stamp_ns int); TransitionError if malformed."""
    labels = tuple(d.label for d in msg.layout.dim)
    if labels != EXTRAS_FIELDS:
        raise TransitionError(f'observation_extras layout labels {list(labels)} != {list(EXTRAS_FIELDS)}')
    n, one = (int(d.size) for d in msg.layout.dim)
    data = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) else np.asarray(
        msg.data, dtype=np.float64)
    off = int(msg.layout.data_offset)
    if one != 1 or len(data) != off + n + 1:
        raise TransitionError(f'observation_extras data has {len(data)} values, layout says {off + n + one}')
    stamp = data[off + n]
    if not (np.isfinite(stamp) and stamp == int(stamp) and stamp >= 0):
        raise TransitionError(f'observation_extras stamp_ns is {stamp}, want a non-negative integer')
    return data[off:off + n], int(stamp)


class Acknowledger:
    """A consumer's half of the bridges' flow control (sim_bridge/flow.py). Per source: the bridge index it
    expects next, published as diagnostic_msgs/KeyValue (key = this node and process, value = the index;
    -1 until it took anything) on that source's `transitions_ack` every `every` transitions taken, and on
    every `beat()` (the node's timer), which also tells the bridge the consumer is alive.

    `subscriptions` (source -> the transitions subscription): beat a source only once that subscription
    has matched its publisher, so a bridge waiting for consumers (wait_for_consumers) starts only when
    this consumer can already receive (DDS discovery matches the two directions at different times)."""

    def __init__(self, node, topics: dict, qos=ACK_QOS, every: int = 32, subscriptions=None):
        self.key = '%s#%d' % (node.get_fully_qualified_name(), os.getpid())
        self.pubs = {src: node.create_publisher(KeyValue, topic, qos) for src, topic in topics.items()}
        self.subscriptions = subscriptions or {}
        self.next = {src: -1 for src in topics}
        self.sent = dict(self.next)
        self.every = every

    def watch(self, source, subscription):
        """Beat `source` only once `subscription` (its transitions reader) has matched a publisher."""
        self.subscriptions[source] = subscription

    def took(self, source, index: int):
        self.next[source] = index + 1
        # a bridge restart numbers from 0 again: tell it at once rather than after `every` more
        if abs(self.next[source] - self.sent[source]) >= self.every or self.next[source] < self.sent[source]:
            self._send(source)

    def beat(self):
        for source in self.pubs:
            sub = self.subscriptions.get(source)
            if sub is None or sub.get_publisher_count():  # (no publisher: no bridge there to tell)
                self._send(source)

    def _send(self, source):
        self.sent[source] = self.next[source]
        self.pubs[source].publish(KeyValue(key=self.key, value=str(self.next[source])))
