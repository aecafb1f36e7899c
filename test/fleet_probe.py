"""A test's eyes and hands on a simulated host: an rclpy process run inside a network namespace (test/netns.py)
that writes what it hears to files the test (in the root namespace, with no DDS of its own there) reads.

    fleet_probe.py talk --topic chatter --rate 20            # std_msgs/Int64 0, 1, 2, ... at 20 Hz
    fleet_probe.py listen --topic chatter --out heard.txt    # one line per message: monotonic time, value
    fleet_probe.py watch --out DIR --sources /env0 /env1     # /diagnostics, episodes, transitions
    fleet_probe.py flood --sources /b0 /b1 --seconds 15 --out sent.json   # synthetic transitions, flat out

watch writes DIR/diag.json (the newest values of every /diagnostics status by name, with the monotonic time
heard as `_t`; replaced atomically every 0.2 s), DIR/episodes.jsonl (every source's episode summaries,
with `source`) and DIR/transitions<source with / as ->.f64 (every transition message's data as float64,
appended as received: one row per message, fixed width per env). CLOCK_MONOTONIC is one clock for all
namespaces, so the test compares these times with its own. watch never acknowledges: it does not hold the
bridges, and it reads with a reliable keep-all reader. flood publishes pre-packed InvertedPendulum transitions
round robin on every source's `transitions` (the bridges' QoS) as fast as it can, once each has a reader, and
writes how many it sent per source; like a bridge without flow control, it never waits for its reader.
"""
import argparse
import json
import os
import sys
import time

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
KEEP_ALL = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)


def talk(node, args):
    from std_msgs.msg import Int64
    pub = node.create_publisher(Int64, args.topic, RELIABLE)
    count = [0]

    def tick():
        pub.publish(Int64(data=count[0]))
        count[0] += 1
    node.create_timer(1.0 / args.rate, tick)


def listen(node, args):
    from std_msgs.msg import Int64
    out = open(args.out, 'a', buffering=1)
    node.create_subscription(Int64, args.topic, lambda m: out.write('%.6f %d\n' % (time.monotonic(), m.data)),
                             RELIABLE)


def source_file(out, source):
    return os.path.join(out, 'transitions%s.f64' % source.replace('/', '-'))


def watch(node, args):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray, String
    os.makedirs(args.out, exist_ok=True)
    diag = {}
    episodes = open(os.path.join(args.out, 'episodes.jsonl'), 'a', buffering=1)
    files = {}

    def on_diag(msg):
        for st in msg.status:
            d = {kv.key: kv.value for kv in st.values}
            d.update(_message=st.message, _t=time.monotonic())
            diag[st.name] = d

    def on_episode(source, msg):
        try:
            summary = json.loads(msg.data)
        except ValueError:
            return
        summary['source'] = source
        episodes.write(json.dumps(summary) + '\n')

    def on_transition(source, msg):
        files[source].write(bytes(memoryview(msg.data)))

    def dump():
        tmp = os.path.join(args.out, 'diag.json.tmp')
        with open(tmp, 'w') as f:
            json.dump(diag, f)
        os.replace(tmp, os.path.join(args.out, 'diag.json'))
        for f in files.values():
            f.flush()

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    for src in args.sources:
        files[src] = open(source_file(args.out, src), 'ab')
        node.create_subscription(String, src + '/episodes', lambda m, s=src: on_episode(s, m), QoSProfile(depth=100))
        node.create_subscription(Float64MultiArray, src + '/transitions', lambda m, s=src: on_transition(s, m),
                                 KEEP_ALL)
    node.create_timer(0.2, dump)


class Watched:
    """The test's side of `watch`: reads what the probe wrote (in the root namespace, no DDS)."""

    def __init__(self, out):
        self.out = out

    def diag(self):
        try:
            with open(os.path.join(self.out, 'diag.json')) as f:
                return json.load(f)
        except (OSError, ValueError):
            return {}

    def value(self, status, key, cast=int, default=None, fresh=None):
        """The newest `key` of `status`; None (default) if absent or, with `fresh`, older than `fresh` s."""
        d = self.diag().get(status)
        if d is None or key not in d or (fresh is not None and time.monotonic() - d['_t'] > fresh):
            return default
        return cast(d[key])

    def rows(self, source, width):
        """Every transition of `source` heard so far, as float64 rows of `width` values."""
        import numpy as np
        try:
            raw = np.fromfile(source_file(self.out, source), dtype=np.float64)
        except OSError:
            return np.zeros((0, width))
        return raw[:len(raw) // width * width].reshape(-1, width)

    def episodes(self, source=None):
        try:
            with open(os.path.join(self.out, 'episodes.jsonl')) as f:
                eps = [json.loads(line) for line in f if line.endswith('\n')]
        except OSError:
            return []
        return [e for e in eps if source is None or e['source'] == source]


def flood(node, args):
    import numpy as np
    from std_msgs.msg import Float64MultiArray

    from detctl_ros.transition_msg import make_transition_msg, pack_into
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1000)
    pubs = [node.create_publisher(Float64MultiArray, s + '/transitions', qos) for s in args.sources]
    end = time.monotonic() + 60
    while not all(p.get_subscription_count() for p in pubs) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    rng = np.random.default_rng(0)
    msg = make_transition_msg(4, 1)
    pack_into(msg, rng.normal(size=4), [0.5], 1.0, rng.normal(size=4), False, False, 0, 0, 0, 0, 1)
    sent, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < args.seconds:
        msg.data[-3] = float(sent)  # the index: the trainer counts what it did not receive as missing
        for p in pubs:
            p.publish(msg)
        sent += 1
    with open(args.out, 'w') as f:
        json.dump({'sent_per_source': sent, 'seconds': time.monotonic() - t0}, f)
    return True  # done: no spinning after it


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = ap.add_subparsers(dest='mode', required=True)
    t = sub.add_parser('talk')
    t.add_argument('--topic', default='chatter')
    t.add_argument('--rate', type=float, default=20.0)
    lp = sub.add_parser('listen')
    lp.add_argument('--topic', default='chatter')
    lp.add_argument('--out', required=True)
    w = sub.add_parser('watch')
    w.add_argument('--out', required=True)
    w.add_argument('--sources', nargs='*', default=[])
    fl = sub.add_parser('flood')
    fl.add_argument('--sources', nargs='+', required=True)
    fl.add_argument('--seconds', type=float, default=15.0)
    fl.add_argument('--out', required=True)
    args = ap.parse_args()
    from detctl_ros.spin import init_with_stop_flag
    stop = init_with_stop_flag()
    node = rclpy.create_node('fleet_probe_%s_%d' % (args.mode, os.getpid()))
    done = {'talk': talk, 'listen': listen, 'watch': watch, 'flood': flood}[args.mode](node, args)
    try:
        while rclpy.ok() and not stop and not done:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
