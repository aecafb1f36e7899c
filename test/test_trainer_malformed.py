"""Malformed transitions over a real topic: rejected with a log line and a counter, never in replay.

A real trainer_node process listens on /bad/transitions; the test publishes good and bad messages from
its own rclpy node, then stops the trainer (SIGINT persists) and reads the persisted replay back."""
import os
import signal

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from detctl_ros.transition_msg import pack_transition
from trainer_harness import Probe, trainer, trainer_status, wait_file


def good(i):
    rng = np.random.default_rng(i)
    return pack_transition(rng.normal(size=4), [0.5], 1.0, rng.normal(size=4), False, False, 0, i, i, i * 40_000_000)


def test_malformed_transitions_are_counted_logged_and_never_inserted(tmp_path):
    from rclpy.serialization import serialize_message

    from detctl_ros.bag import BagWriter
    # a recorded bag prefills replay first (bags parameter): 20 good transitions and one malformed message
    path = str(tmp_path / 'prefill.mcap')
    w = BagWriter(path)
    w.add_topic('/rec/transitions', 'std_msgs/msg/Float64MultiArray')
    for i in range(20):
        w.write('/rec/transitions', serialize_message(good(1000 + i)), i)
    w.write('/rec/transitions', serialize_message(Float64MultiArray(data=[1.0])), 99)
    w.close()
    run = str(tmp_path / 'run')
    t = trainer(tmp_path, run, sources=['/bad'], algo='td3', persist_period=0.0, learning_starts=100000,
                bags=[path])
    probe = Probe()
    try:
        assert wait_file(os.path.join(run, 'checkpoints', 'latest', 'manifest.json'), 90, t)
        pub = probe.node.create_publisher(Float64MultiArray, '/bad/transitions',
                                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 30, [t])

        wrong_labels = good(100)
        wrong_labels.layout.dim[0].label = 'observation'
        short_data = good(101)
        short_data.data = short_data.data[:-1]
        no_layout = Float64MultiArray(data=list(good(102).data))
        nan_obs = pack_transition([0.0, np.nan, 0.0, 0.0], [0.5], 1.0, np.zeros(4), False, False, 0, 3, 103, 0)
        inf_reward = pack_transition(np.zeros(4), [0.5], np.inf, np.zeros(4), False, False, 0, 4, 104, 0)
        wrong_size = pack_transition(np.zeros(5), [0.5], 1.0, np.zeros(5), False, False, 0, 5, 105, 0)
        too_much_action = pack_transition(np.zeros(4), [30.0], 1.0, np.zeros(4), False, False, 0, 6, 106, 0)
        bad_flag = good(107)
        bad_flag.data[2 * 4 + 2] = 0.5  # terminated must be 0 or 1
        extra_dim = good(108)
        extra_dim.layout.dim.append(MultiArrayDimension(label='extra', size=1, stride=1))
        bad = [wrong_labels, short_data, no_layout, nan_obs, inf_reward, wrong_size, too_much_action, bad_flag,
               extra_dim]
        goods = [good(i) for i in range(10)]
        # good and bad interleaved, then a re-sent good one (same index: a duplicate)
        for i, m in enumerate(goods):
            pub.publish(m)
            if i < len(bad):
                pub.publish(bad[i])
        pub.publish(good(9))
        st = trainer_status()
        # malformed: labels, short data, no layout, bad flag, extra dim; non_finite: NaN obs, Inf reward
        want = {'malformed': 5 + 1, 'non_finite': 2, 'wrong_size': 1, 'action_out_of_range': 1, 'duplicate': 1}
        done = lambda: all(probe.value(st, 'rejected_' + k, int, -1) == v for k, v in want.items()) and \
            probe.value(st, 'replay_size', int) == 20 + 10
        assert probe.spin_until(done, 30, [t]), probe.diag.get(st)
        assert probe.value(trainer_status('/bad'), 'received', int) == 10
        log = t.text()
        for reason in want:
            assert '[%s]' % reason in log, (reason, log[-3000:])
        assert 'not inserted' in log and 'replay prefilled with 20 transitions' in log

        assert t.stop(signal.SIGINT) == 0
        with np.load(os.path.join(run, 'learner', 'replay.npz'), allow_pickle=False) as z:
            assert z['obs'].shape == (30, 4)
            sent = np.array([np.frombuffer(m.data, dtype=np.float64)[:4] for m in [good(1000 + i) for i in range(20)]
                             + goods], dtype=np.float32)
            np.testing.assert_array_equal(z['obs'], sent)
            assert np.isfinite(z['obs']).all() and np.isfinite(z['rew']).all()
    finally:
        t.stop()
        probe.close()
