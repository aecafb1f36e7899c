"""MCAP bags in rosbag2's layout, written and read with the `mcap` / `mcap-ros2-support` packages.

What `ros2 bag info` / `ros2 bag play` (rosbag2_storage_mcap) expect, and what we write:
- header profile `ros2`; one schema per message type, named `pkg/msg/Type`, encoding `ros2msg`, holding the
  .msg text followed by every nested type's text after a `====...` + `MSG: pkg/Type` line (the full
  definition, so tools without the message packages can decode it);
- one channel per topic, message encoding `cdr`, metadata `offered_qos_profiles` (YAML list of the
  publishers' QoS, what `ros2 bag play` re-offers);
- messages are the CDR bytes exactly as received (raw subscriptions): nothing is re-encoded, so a bag
  replays bit-identical messages. log_time = receive time, publish_time = the publisher's source timestamp.
"""
from __future__ import annotations

import collections
import os
import re

from mcap.reader import make_reader
from mcap.writer import Writer

from detctl_ros import package_uri

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
              'uint32', 'int64', 'uint64', 'string', 'wstring'}
SEPARATOR = '=' * 80
TRANSITION_TYPE = 'std_msgs/msg/Float64MultiArray'


class BagError(ValueError):
    """A bag (or a topic in it) that cannot be used; the message says which and why."""


# ---------------------------------------------------------------------------------------------- schemas
def _msg_file(pkg, name):
    """The installed .msg text: <prefix>/share/<pkg>/msg/<name>.msg under AMENT_PREFIX_PATH or this venv."""
    prefixes = package_uri.ament_prefixes()
    for prefix in prefixes:
        path = os.path.join(prefix, 'share', pkg, 'msg', name + '.msg')
        if os.path.exists(path):
            with open(path) as f:
                return f.read()
    raise BagError('no definition of %s/msg/%s under %s (is the message package installed?)' % (
        pkg, name, [os.path.join(p, 'share') for p in prefixes]))


def _nested_types(pkg, text):
    """Non-primitive field types of a .msg text, as (pkg, Type), in order of appearance."""
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        ftype, rest = (line.split(None, 1) + [''])[:2]
        if re.match(r'^\w+\s*=', rest):
            continue  # a constant: "int8 FOO=1"
        base = re.sub(r'\[.*\]$', '', ftype)
        base = re.sub(r'<=\d+$', '', base)
        if base in PRIMITIVES:
            continue
        parts = base.split('/')
        out.append((parts[0], parts[-1]) if len(parts) > 1 else (pkg, parts[0]))
    return out


def message_definition(type_name):
    """rosbag2's `ros2msg` schema text for e.g. 'std_msgs/msg/Float64MultiArray' (nested types appended)."""
    pkg, _, name = type_name.split('/')
    main = _msg_file(pkg, name)
    parts, seen = [main.rstrip('\n')], set()
    todo = collections.deque(_nested_types(pkg, main))
    while todo:
        p, n = todo.popleft()
        if (p, n) in seen:
            continue
        seen.add((p, n))
        text = _msg_file(p, n)
        parts.append('%s\nMSG: %s/%s\n%s' % (SEPARATOR, p, n, text.rstrip('\n')))
        todo.extend(_nested_types(p, text))
    return '\n'.join(parts) + '\n'


def qos_yaml(profiles):
    """offered_qos_profiles in rosbag2's YAML (enum values as integers, durations as sec/nsec)."""
    def dur(d):
        ns = int(getattr(d, 'nanoseconds', 0) or 0)
        if ns <= 0:  # "infinite" / unspecified, as rosbag2 writes it
            return '    sec: 2147483647\n    nsec: 4294967295'
        return '    sec: %d\n    nsec: %d' % divmod(ns, 1_000_000_000)
    out = []
    for q in profiles:
        out.append('- history: %d\n  depth: %d\n  reliability: %d\n  durability: %d\n  deadline:\n%s\n'
                   '  lifespan:\n%s\n  liveliness: %d\n  liveliness_lease_duration:\n%s\n'
                   '  avoid_ros_namespace_conventions: false' % (
                       int(q.history), int(q.depth), int(q.reliability), int(q.durability), dur(q.deadline),
                       dur(q.lifespan), int(q.liveliness), dur(q.liveliness_lease_duration)))
    return '\n'.join(out) + '\n' if out else ''


# ---------------------------------------------------------------------------------------------- writing
class BagWriter:
    """An .mcap file in rosbag2's layout. add_topic() once per topic, write() raw CDR bytes, close()."""

    def __init__(self, path):
        self.path = path
        os.makedirs(os.path.dirname(os.path.abspath(path)) or '.', exist_ok=True)
        self._f = open(path, 'wb')
        self._w = Writer(self._f)
        self._w.start(profile='ros2', library='detctl_ros')
        self._schemas = {}
        self.channels = {}    # topic -> channel id
        self.types = {}       # topic -> type name
        self.counts = collections.Counter()
        self._seq = collections.Counter()

    def add_topic(self, topic, type_name, qos_profiles=()):
        if topic in self.channels:
            return self.channels[topic]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._w.register_schema(
                name=type_name, encoding='ros2msg', data=message_definition(type_name).encode())
        cid = self._w.register_channel(topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
                                       metadata={'offered_qos_profiles': qos_yaml(qos_profiles)})
        self.channels[topic], self.types[topic] = cid, type_name
        return cid

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        self._seq[topic] += 1
        self._w.add_message(channel_id=self.channels[topic], log_time=int(log_time_ns), data=bytes(data),
                            publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
                            sequence=self._seq[topic])
        self.counts[topic] += 1

    def close(self):
        if self._f is None:
            return
        self._w.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        self._f = None


# ---------------------------------------------------------------------------------------------- reading
BagMessage = collections.namedtuple('BagMessage', 'topic type_name log_time publish_time data')


def read_messages(paths, topics=None):
    """Messages of one or more bags (in each bag's log-time order) -> BagMessage with the raw CDR bytes."""
    for path in [paths] if isinstance(paths, str) else paths:
        if not os.path.isfile(path):
            raise BagError('bag %s does not exist' % path)
        with open(path, 'rb') as f:
            try:
                reader = make_reader(f)
                header = reader.get_header()
                if header.profile != 'ros2':
                    raise BagError('%s has MCAP profile %r, not ros2' % (path, header.profile))
                for schema, channel, msg in reader.iter_messages(topics=topics):
                    if channel.message_encoding != 'cdr' or schema is None or schema.encoding != 'ros2msg':
                        raise BagError('%s: topic %s is %s/%s, not cdr/ros2msg' % (
                            path, channel.topic, channel.message_encoding, schema and schema.encoding))
                    yield BagMessage(channel.topic, schema.name, msg.log_time, msg.publish_time, msg.data)
            except BagError:
                raise
            except Exception as e:  # noqa: BLE001 - truncated/corrupt container: say so, never crash
                raise BagError('%s is not a readable MCAP file: %s' % (path, e)) from e


def topics_of(paths):
    """{topic: (type_name, message_count)} over the bags (from the summary when there is one)."""
    out = {}
    for m in read_messages(paths):
        t, n = out.get(m.topic, (m.type_name, 0))
        out[m.topic] = (t, n + 1)
    return out


def message_class(type_name):
    """'std_msgs/msg/String' -> the installed Python message class (BagError if it is not installed)."""
    import importlib
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise BagError('%r is not a message type name (pkg/msg/Type)' % type_name)
    try:
        return getattr(importlib.import_module('%s.msg' % parts[0]), parts[2])
    except (ImportError, AttributeError) as e:
        raise BagError('message type %s is not installed: %s' % (type_name, e)) from e


def deserialize(bag_msg):
    """BagMessage -> the rclpy message object (the installed type, decoded from the CDR bytes)."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(bag_msg.data, message_class(bag_msg.type_name))


def source_of(topic):
    """'/env0/transitions' -> '/env0' (the bridge namespace: per-source accounting as in trainer_node)."""
    return topic.rsplit('/', 1)[0]


def read_transitions(paths, rejected=None, log=None):
    """(source, transition dict) for every transition-stream message in the bags. Malformed messages are
    counted in `rejected` (a Counter) and logged, never returned."""
    from detctl_ros.transition_msg import TransitionError, unpack_transition
    for m in read_messages(paths):
        if m.type_name != TRANSITION_TYPE or not m.topic.endswith('transitions'):
            continue
        try:
            tr = unpack_transition(deserialize(m))
        except TransitionError as e:
            reason = 'non_finite' if 'NaN' in str(e) else 'malformed'
            if rejected is not None:
                rejected[reason] += 1
            if log is not None and (rejected is None or rejected[reason] <= 3):
                log('rejected transition in %s at %d [%s]: %s' % (m.topic, m.log_time, reason, e))
            continue
        yield source_of(m.topic), tr


def env_of(paths):
    """(env_id, env_kwargs) from a recorded sim_bridge env_spec topic, or (None, None) if none was recorded."""
    import json
    for m in read_messages(paths):
        if m.topic.endswith('env_spec') and m.type_name == 'std_msgs/msg/String':
            try:
                doc = json.loads(deserialize(m).data)
            except ValueError:
                continue
            if doc.get('env'):
                return doc['env'], doc.get('env_kwargs') or {}
    return None, None
