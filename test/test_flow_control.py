"""Flow control of the transitions stream over real topics: a lockstep bridge holds its next step while an
acknowledging consumer is `transitions_window` behind, so a consumer slower than the sim loses nothing.

The consumer is this test's rclpy node, made slow on purpose (3 ms per transition, a keep-last-64 reader) and
acknowledging with the same `Acknowledger` the trainer uses. Without flow control (window 0) the same
consumer loses transitions: the check that the mechanism, not luck, keeps the stream whole. A consumer that
gets stuck holds the bridge while it lives, and stops holding it as soon as it exits.
"""
import re
import time

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from detctl_ros.transition_msg import Acknowledger, unpack_transition
from trainer_harness import ENV_ID, Probe, bridge, bridge_status, explorer

READER_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=64)


@pytest.fixture(scope='module')
def actor(tmp_path_factory):
    from policies.config import load_config
    from policies.online import OnlineLearner
    path = str(tmp_path_factory.mktemp('flow') / 'actor')
    return OnlineLearner(load_config('td3', ENV_ID, sets=['hidden=[16,16]'])).save_actor(path)


def slow_consumer_run(tmp_path, actor, window, n=600):
    probe = Probe('slow_consumer')
    got = []
    acks = Acknowledger(probe.node, {'': '/transitions_ack'}, every=4)

    def on_transition(msg):
        tr = unpack_transition(msg)
        got.append(tr['index'])
        acks.took('', tr['index'])
        time.sleep(0.003)  # a consumer ~3x slower than the lockstep loop

    probe.node.create_subscription(Float64MultiArray, '/transitions', on_transition, READER_QOS)
    probe.node.create_timer(0.1, acks.beat)
    procs = [bridge(tmp_path, transitions_depth=32, transitions_window=window)]
    try:
        # the bridge sees this reader before anything steps, so the stream starts at index 0
        assert probe.spin_until(lambda: probe.node.count_publishers('/transitions') > 0, 60, procs)
        probe.spin_for(1.0)
        procs.append(explorer(tmp_path, actor, sigma=0.8))
        assert probe.spin_until(lambda: len(got) >= n, 120, procs), len(got)
        procs.pop().stop()
        probe.spin_for(1.5)  # take what is still queued, and the bridge's diagnostics
        holds = probe.value(bridge_status(), 'ack_holds', int)
        published = probe.value(bridge_status(), 'index', int)
    finally:
        for p in reversed(procs):
            p.stop()
        probe.close()
    return got, holds, published


def test_a_slow_acknowledging_consumer_loses_nothing(tmp_path, actor):
    got, holds, published = slow_consumer_run(tmp_path, actor, window=16)
    # from the first one it received (the bridge may step a little before it discovers this reader) on,
    # every index, and everything the bridge published
    assert got == list(range(got[0], got[0] + len(got))), [i for a, i in zip(got, got[1:]) if i != a + 1][:10]
    assert got[0] + len(got) == published
    assert holds > 0  # and it was the bridge's holding that made it so: the consumer was slower


def test_without_flow_control_the_same_consumer_loses_transitions(tmp_path, actor):
    got, holds, published = slow_consumer_run(tmp_path, actor, window=0)
    assert holds == 0
    assert published > got[0] + len(got) and got != list(range(got[0], got[0] + len(got))), (published, len(got))


def test_a_consumer_that_stops_holds_the_bridge_until_it_exits(tmp_path, actor):
    consumer, watcher = Probe('stuck_consumer'), Probe('bridge_watcher')
    acks = Acknowledger(consumer.node, {'': '/transitions_ack'}, every=4)
    got = []

    def on_transition(msg):
        if len(got) < 200:  # takes 200, then is stuck: alive (it still beats) but takes nothing more
            got.append(unpack_transition(msg)['index'])
            acks.took('', got[-1])

    consumer.node.create_subscription(Float64MultiArray, '/transitions', on_transition, READER_QOS)
    consumer.node.create_timer(0.1, acks.beat)
    procs = [bridge(tmp_path, transitions_depth=32, transitions_window=16, ack_timeout=30.0)]
    closed = False
    try:
        assert consumer.spin_until(lambda: consumer.node.count_publishers('/transitions') > 0, 60, procs)
        consumer.spin_for(1.0)
        procs.append(explorer(tmp_path, actor, sigma=0.8))
        status = bridge_status()
        held = lambda: watcher.value(status, 'held_for_consumer', int) == 1

        def both():
            consumer.executor.spin_once(timeout_sec=0.01)
            return held()
        assert watcher.spin_until(both, 60, procs), watcher.diag.get(status)
        consumer.spin_for(2.0)  # still alive and beating: the bridge keeps waiting, however long
        watcher.spin_for(1.5)
        # held at the window: at most 16 past what the consumer acknowledged (+1: the step in flight)
        assert held() and watcher.value(status, 'index', int) <= got[-1] + 1 + 16 + 1, \
            (got[-1], watcher.diag.get(status))
        consumer.close()  # it exits: the bridge stops waiting at once, long before ack_timeout (30 s)
        closed = True
        t0 = time.monotonic()
        assert watcher.spin_until(lambda: (watcher.value(status, 'index', int) or 0) > 2000, 20, procs), \
            watcher.diag.get(status)
        assert time.monotonic() - t0 < 15 and watcher.value(status, 'ack_expired', int) == 1
    finally:
        for p in reversed(procs):
            p.stop()
        if not closed:
            consumer.close()
        watcher.close()


def test_a_bridge_waiting_for_a_consumer_starts_once_it_can_receive_and_it_gets_index_0(tmp_path, actor):
    """wait_for_consumers:=1: the explorer is up but the bridge publishes no state until a consumer both
    matched its transitions and acknowledges (it does once its reader matched the bridge's writer); that
    consumer then has the stream from index 0, with nothing before it lost."""
    # a window below this consumer's 64-deep reader queue, as in the tests above
    procs = [explorer(tmp_path, actor, sigma=0.8),
             bridge(tmp_path, wait_for_consumers=1, transitions_depth=32, transitions_window=16)]
    watcher = Probe('bridge_watcher')
    consumer = None
    try:
        status = bridge_status()
        assert watcher.spin_until(lambda: watcher.value(status, 'index', int) is not None, 60, procs)
        watcher.spin_for(3.0)  # the explorer is ready to answer; the bridge keeps waiting
        assert watcher.value(status, 'index', int) == 0 and watcher.value(status, 'steps', int) == 0, watcher.dump()
        assert 'waiting for 1 transitions consumer(s)' in procs[1].text()
        consumer = Probe('late_consumer')
        got = []
        sub = consumer.node.create_subscription(
            Float64MultiArray, '/transitions', lambda m: (got.append(unpack_transition(m)['index']),
                                                         acks.took('', got[-1])), READER_QOS)
        acks = Acknowledger(consumer.node, {'': '/transitions_ack'}, every=4, subscriptions={'': sub})
        consumer.node.create_timer(0.1, acks.beat)
        assert consumer.spin_until(lambda: len(got) >= 300, 60, procs), (len(got), procs[1].text()[-2000:])
        assert got[:300] == list(range(300))
        assert re.search(r'1 transitions consumer\(s\) after [\d.]+ s: starting', procs[1].text())
    finally:
        for p in reversed(procs):
            p.stop()
        watcher.close()
        if consumer is not None:
            consumer.close()
