"""MCAP bags: the container is what rosbag2 writes (profile ros2, ros2msg schemas, CDR, QoS metadata), every
recorded message round-trips byte for byte, and `detctl train --from-bag` turns a recording into a normal
checkpoint. The recording test runs real processes: sim_bridge + policy_node + `detctl record`."""
import collections
import json
import os
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from detctl_ros import bag
from detctl_ros.transition_msg import pack_transition
from trainer_harness import BIN, ENV_ID, Probe, Proc, bridge, bridge_status, explorer

QOS_FIELDS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness')


def transition(i, obs_dim=4):
    rng = np.random.default_rng(i)
    return pack_transition(rng.normal(size=obs_dim), [rng.uniform(-3, 3)], 1.0, rng.normal(size=obs_dim),
                           i % 50 == 49, False, i // 50, i % 50, i, i * 40_000_000)


def test_container_layout_and_schema_decode(tmp_path):
    path = str(tmp_path / 'b.mcap')
    w = bag.BagWriter(path)
    w.add_topic('/env0/transitions', 'std_msgs/msg/Float64MultiArray')
    w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    w.add_topic('/env0/env_spec', 'std_msgs/msg/String')
    msgs = [('/env0/transitions', transition(i)) for i in range(5)]
    js = JointState(name=['slider', 'hinge'], position=[0.1, -0.2], velocity=[1.0, 2.0], effort=[0.5, 0.0])
    js.header.stamp.sec, js.header.frame_id = 7, 'base'
    msgs += [('/joint_states', js), ('/env0/env_spec', String(data=json.dumps({'env': ENV_ID, 'env_kwargs': {}})))]
    for k, (topic, m) in enumerate(msgs):
        w.write(topic, serialize_message(m), 1_000 + k)
    w.close()

    with open(path, 'rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == 'ros2'
        summary = r.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            'std_msgs/msg/Float64MultiArray': 'ros2msg', 'sensor_msgs/msg/JointState': 'ros2msg',
            'std_msgs/msg/String': 'ros2msg'}
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr' and 'offered_qos_profiles' in ch.metadata
        # the schema text alone decodes the CDR (what tools without the message packages do)
        decoded = [(ch.topic, d) for _, ch, _, d in r.iter_decoded_messages()]
    assert [t for t, _ in decoded] == [t for t, _ in msgs]
    for (_, d), (_, m) in zip(decoded[:5], msgs[:5]):
        assert [x.label for x in d.layout.dim] == [x.label for x in m.layout.dim]
        np.testing.assert_array_equal(np.asarray(d.data), np.asarray(m.data))
    d = decoded[5][1]
    assert d.name == js.name and list(d.position) == list(js.position) and d.header.frame_id == 'base'
    assert d.header.stamp.sec == 7
    # and the installed types read back exactly what was written (compared as messages, field by field: the
    # CDR alignment padding is not zeroed by rclpy's serializer, so two serializations of one message can
    # differ in those bytes -- this comparison of bytes once failed CI on exactly that)
    back = list(bag.read_messages(path))
    assert [bag.deserialize(b) for b in back] == [m for _, m in msgs]
    assert bag.env_of(path) == (ENV_ID, {})
    assert bag.topics_of(path)['/env0/transitions'] == ('std_msgs/msg/Float64MultiArray', 5)


def test_qos_metadata_is_rosbag2_yaml():
    import yaml
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    (doc,) = yaml.safe_load(bag.qos_yaml([q]))
    assert set(QOS_FIELDS) <= set(doc)
    assert (doc['reliability'], doc['durability'], doc['depth']) == (1, 1, 1)
    assert doc['deadline'] == {'sec': 2147483647, 'nsec': 4294967295}  # "infinite", as rosbag2 writes it


def test_bad_bags_fail_clearly(tmp_path):
    with pytest.raises(bag.BagError, match='does not exist'):
        list(bag.read_messages(str(tmp_path / 'missing.mcap')))
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all' * 10)
    with pytest.raises(bag.BagError, match='not a readable MCAP'):
        list(bag.read_messages(str(junk)))
    good = str(tmp_path / 'g.mcap')
    w = bag.BagWriter(good)
    w.add_topic('/transitions', 'std_msgs/msg/Float64MultiArray')
    for i in range(50):
        w.write('/transitions', serialize_message(transition(i)), i)
    w.close()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(open(good, 'rb').read()[:300])
    with pytest.raises(bag.BagError):
        list(bag.read_messages(str(cut)))


def test_train_from_bag_rejects_malformed_and_writes_a_checkpoint(tmp_path):
    from policies.actor import load_actor
    path = str(tmp_path / 'mixed.mcap')
    w = bag.BagWriter(path)
    w.add_topic('/env0/transitions', 'std_msgs/msg/Float64MultiArray')
    w.add_topic('/env0/env_spec', 'std_msgs/msg/String')
    w.write('/env0/env_spec', serialize_message(String(data=json.dumps({'env': ENV_ID}))), 0)
    bad = [Float64MultiArray(data=[1.0, 2.0]), transition(900, obs_dim=6),
           pack_transition([np.nan] * 4, [0.0], 0.0, [0.0] * 4, False, False, 0, 0, 901, 0)]
    for i in range(300):
        w.write('/env0/transitions', serialize_message(transition(i)), 10 + i)
        if i < len(bad):
            w.write('/env0/transitions', serialize_message(bad[i]), 10 + i)
    w.close()
    rejected = collections.Counter()
    assert len(list(bag.read_transitions(path, rejected))) == 301  # the wrong-size one is the learner's call
    assert rejected == {'malformed': 1, 'non_finite': 1}
    run = str(tmp_path / 'run')
    out = subprocess.run([os.path.join(BIN, 'detctl'), 'train', '--algo', 'td3', '--from-bag', path, '--updates',
                          '50', '--run-dir', run, '--set', 'hidden=[16,16]', '--set', 'batch_size=32'],
                         capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert out.returncode == 0, out.stderr[-3000:]
    final = out.stdout.strip().splitlines()[-1]
    assert final == os.path.join(run, 'final') and 'rejected' in out.stdout
    m = json.load(open(os.path.join(final, 'manifest.json')))
    assert (m['algo'], m['env_id'], m['updates'], m['env_steps']) == ('td3', ENV_ID, 50, 300)
    with np.load(os.path.join(run, 'learner', 'replay.npz'), allow_pickle=False) as z:
        assert z['obs'].shape == (300, 4) and np.isfinite(z['obs']).all()
    assert load_actor(final).act(np.zeros(4)).shape == (1,)


def test_record_a_run_every_message_round_trips_then_train_from_it(tmp_path):
    from policies.actor import load_actor
    from policies.config import load_config
    from policies.online import OnlineLearner
    actor = OnlineLearner(load_config('td3', ENV_ID, sets=['hidden=[16,16]'])).save_actor(str(tmp_path / 'actor'))
    out = str(tmp_path / 'run.mcap')
    probe = Probe('bag_probe')
    live = []
    # raw: the bytes as they came off the wire, to compare with the recorder's byte for byte
    probe.node.create_subscription(Float64MultiArray, '/transitions', lambda m: live.append(bytes(m)), 1000, raw=True)
    b = bridge(tmp_path)
    procs = [b]
    try:
        rec = Proc('detctl', ['record', '/transitions', '/env_spec', '/episodes', '-o', out], log_dir=tmp_path,
                   name='record')
        procs.append(rec)
        assert probe.spin_until(lambda: '[detctl] recording' in rec.text(), 60, procs), rec.text()
        procs.append(explorer(tmp_path, actor, sigma=0.8))
        assert probe.spin_until(lambda: len(live) >= 1500, 120, procs), len(live)
        procs.pop().stop()  # the explorer: the lockstep bridge stops stepping
        probe.spin_for(1.5)
        published = probe.value(bridge_status(), 'index', int)
        assert probe.value(bridge_status(), 'consumers', int) == 1  # the recorder acknowledges (flow control)
        assert rec.stop() == 0, rec.text()
        assert 'recorded' in rec.text()
    finally:
        for p in reversed(procs):
            p.stop()
        probe.close()

    assert published == len(live)
    recorded = [m for m in bag.read_messages(out) if m.topic == '/transitions']
    assert len(recorded) == published  # nothing lost by the recorder
    assert [bytes(m.data) for m in recorded] == live  # byte for byte, in order
    # decoded through the bag's own schema, too
    with open(out, 'rb') as f:
        dec = [d for _, _, _, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=['/transitions'])]
    assert all(np.array_equal(np.asarray(d.data), np.frombuffer(bag.deserialize(m).data, dtype=np.float64))
               for d, m in zip(dec, recorded))
    indices = [tr['index'] for _, tr in bag.read_transitions(out)]
    assert indices == list(range(published))
    assert bag.env_of(out) == (ENV_ID, {})  # the latched env_spec was recorded
    assert bag.topics_of(out)['/episodes'][1] >= 1

    run = str(tmp_path / 'offline')
    res = subprocess.run([os.path.join(BIN, 'detctl'), 'train', '--algo', 'td3', '--from-bag', out, '--updates', '100',
                          '--run-dir', run, '--set', 'hidden=[16,16]', '--set', 'batch_size=64'],
                         capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert res.returncode == 0, res.stderr[-3000:]
    final = res.stdout.strip().splitlines()[-1]
    m = json.load(open(os.path.join(final, 'manifest.json')))
    assert (m['env_id'], m['updates'], m['env_steps']) == (ENV_ID, 100, published)
    assert load_actor(final).act(np.zeros(4)).shape == (1,)
