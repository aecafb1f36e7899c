"""detctl_ros.spin's wait-set loop runs on rclpy internals that are not public API: it is used only where
waitset_support() finds them (a tested rclpy major version, the pieces present), and otherwise the same
call spins the executor, whose subscription callbacks then get the messages. Real rclpy, in process."""
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Int32

from detctl_ros import spin as spin_mod


def test_the_pinned_rclpy_supports_the_waitset_loop():
    assert spin_mod.waitset_support() == (True, '')


def test_an_untested_rclpy_major_version_is_refused_with_the_reason():
    ok, why = spin_mod.waitset_support(version=(8, 0, 1))
    assert not ok and '8.0.1' in why and 'major 7' in why
    assert spin_mod.waitset_support(version=(7, 9))[0]


def _serve(kind, messages=20):
    """Spin a node while a thread publishes to its subscription; which path each message came by."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('spin_guard_probe', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    got, stop = [], []

    def by(path):
        def take(msg):
            got.append(path)
            if len(got) >= messages:
                stop.append('done')
        return take
    sub = node.create_subscription(Int32, 'spin_guard', by('executor'), 100)
    pub = node.create_publisher(Int32, 'spin_guard', 100)

    def publish():   # from outside the loop, as another process's messages arrive
        while not stop:
            pub.publish(Int32(data=7))
            time.sleep(0.01)
    publisher = threading.Thread(target=publish, daemon=True)
    deadline = threading.Timer(20.0, lambda: stop.append('timeout'))
    publisher.start()
    deadline.start()
    try:
        spin_mod.spin(node, executor, kind, [(sub, by('waitset'))], stop)
    finally:
        deadline.cancel()
        stop.append('end')
        publisher.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return stop[0], set(got)


def test_the_waitset_loop_serves_its_hot_subscription():
    # (the executor's own turns, between waits, may take one that arrived just then)
    done, paths = _serve('waitset')
    assert done == 'done' and 'waitset' in paths


def test_without_support_the_executor_serves_the_same_subscription(monkeypatch):
    monkeypatch.setattr(spin_mod, 'waitset_support', lambda: (False, 'rclpy 8.0.0 is not a tested version'))
    assert _serve('waitset') == ('done', {'executor'})


@pytest.mark.parametrize('kind', ['single', 'events'])
def test_the_executor_kinds_use_the_subscription_callbacks(kind):
    assert _serve(kind) == ('done', {'executor'})
