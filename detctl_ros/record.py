"""`detctl record`: write chosen topics to an .mcap bag that `ros2 bag info` / `ros2 bag play` accept.

    detctl record /transitions /env_spec /episodes -o runs/pendulum.mcap --duration 60

Messages are stored as the CDR bytes received (raw subscriptions, nothing re-encoded); the container
layout (schemas, QoS metadata) is in detctl_ros/bag.py. Each topic's type and QoS come from its publishers
(so latched topics such as env_spec are recorded too); `TOPIC:TYPE` subscribes at once without waiting for
a publisher. Stops on SIGINT/SIGTERM, after --duration seconds or after --max-messages messages.
A bridge's `transitions` topic is acknowledged on `transitions_ack` like the trainer does, so a lockstep
bridge waits for a recorder that falls behind instead of outrunning it (sim_bridge/flow.py).
"""
import os
import signal
import sys
import time


def add_parser(sub):
    p = sub.add_parser('record', help='record topics to an MCAP bag (rosbag2 layout, ros2msg + CDR)')
    p.add_argument('topics', nargs='+', metavar='TOPIC[:TYPE]',
                   help='topic names (absolute, or relative to /); TOPIC:pkg/msg/Type skips discovery')
    p.add_argument('-o', '--output', required=True, metavar='BAG.mcap')
    p.add_argument('--duration', type=float, default=0.0, help='seconds to record (0 = until SIGINT)')
    p.add_argument('--max-messages', type=int, default=0, help='stop after this many messages in all (0 = no limit)')
    p.add_argument('--discovery-timeout', type=float, default=10.0,
                   help='seconds to wait for a publisher of each topic given without a type')
    p.add_argument('--depth', type=int, default=10000, help='subscription queue depth (keep-last)')
    return p


def _subscription_qos(infos, depth):
    """Reliable unless a publisher is best-effort; transient-local only if every publisher is (else the
    subscription would not match the volatile ones). What `ros2 bag record` does, too."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    qos = [i.qos_profile for i in infos]
    best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in qos)
    latched = bool(qos) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in qos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def run(args):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')  # joins the caller's domain, locally
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from detctl_ros.bag import BagError, BagWriter, message_class
    from detctl_ros.spin import wall_timer

    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda s, f: stop.append(s))
    signal.signal(signal.SIGTERM, lambda s, f: stop.append(s))
    node = Node('detctl_record')
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    writer = BagWriter(args.output)
    total = [0]
    acks = {}  # transitions topic -> Acknowledger

    def acknowledger(topic, type_name):
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import Float64MultiArray
        from detctl_ros.transition_msg import Acknowledger, TransitionError, unpack_transition
        if type_name != 'std_msgs/msg/Float64MultiArray' or not topic.endswith('/transitions'):
            return None
        ack = Acknowledger(node, {topic: topic + '_ack'})  # told its subscription below (beats once matched)
        acks[topic] = ack

        def took(data):
            try:
                ack.took(topic, unpack_transition(deserialize_message(data, Float64MultiArray))['index'])
            except TransitionError:
                pass  # recorded as it came; only well-formed transitions carry an index to acknowledge
        return took

    def subscribe(topic, type_name, infos):
        writer.add_topic(topic, type_name, [i.qos_profile for i in infos])
        took = acknowledger(topic, type_name)

        def on_message(data, info, topic=topic):
            writer.write(topic, data, time.time_ns(), info.get('source_timestamp') or None)
            total[0] += 1
            if took is not None:
                took(data)
        sub = node.create_subscription(message_class(type_name), topic, on_message,
                                       _subscription_qos(infos, args.depth), raw=True)
        if took is not None:
            acks[topic].watch(topic, sub)

    try:
        pending = {}
        for item in args.topics:
            topic, _, type_name = item.partition(':')
            topic = topic if topic.startswith('/') else '/' + topic
            if type_name:
                subscribe(topic, type_name, [])
            else:
                pending[topic] = time.monotonic() + args.discovery_timeout
        while pending and not stop:
            for topic in list(pending):
                infos = node.get_publishers_info_by_topic(topic)
                types = sorted({i.topic_type for i in infos})
                if len(types) > 1:
                    raise BagError('topic %s has publishers of several types %s' % (topic, types))
                if types:
                    subscribe(topic, types[0], infos)
                    del pending[topic]
                elif time.monotonic() > pending[topic]:
                    print('detctl record: warning: no publisher of %s within %.0f s; not recorded (give '
                          '%s:pkg/msg/Type to wait for it)' % (topic, args.discovery_timeout, topic),
                          file=sys.stderr, flush=True)
                    del pending[topic]
            executor.spin_once(timeout_sec=0.05)
        if not writer.channels:
            raise BagError('none of %s has a publisher: nothing to record' % args.topics)
        print('[detctl] recording %s -> %s' % (', '.join('%s (%s)' % kv for kv in writer.types.items()),
                                              args.output), flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else float('inf')
        wall_timer(node, 0.1, lambda: [a.beat() for a in acks.values()])
        while not stop and time.monotonic() < t_end and not (args.max_messages and total[0] >= args.max_messages):
            executor.spin_once(timeout_sec=0.05)
    except BagError as e:
        print('detctl record: error: %s' % e, file=sys.stderr, flush=True)
        return 2
    finally:
        writer.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print('[detctl] recorded %d messages (%s) -> %s' % (
        total[0], ', '.join('%s: %d' % (t, writer.counts[t]) for t in writer.channels), args.output), flush=True)
    return 0
