"""policy_node + sim_bridge in lockstep over real topics (both real executables, real DDS on loopback).

- A full episode over topics has exactly `detctl eval`'s return for the same seed (joint-state-only
  models), and within 1e-9 relative for a floating-base model (odom twist frame round trip).
- Hot reload mid-episode: every step is answered (no lockstep timeout, no burst), the applied actions are
  the old actor's up to one step and the new actor's from the next, and a corrupt checkpoint is refused
  while the new one keeps serving.
"""
import json
import os
import re
import shutil
import subprocess

import pytest
import torch
from rclpy.qos import QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from detctl_ros.transition_msg import unpack_transition
from policy_node_harness import BIN, Probe, Proc, ckpt_for

torch.set_num_threads(1)


def detctl_eval(ckpt, seed):
    out = subprocess.run([os.path.join(BIN, 'detctl'), 'eval', ckpt, '--episodes', '1', '--seed', str(seed),
                          '--json'], check=True, capture_output=True, text=True, timeout=300, env=dict(os.environ))
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return res['returns'][0], res['lengths'][0]


class EpisodeProbe(Probe):
    """Probe that also records the bridge's episode summaries and transitions."""

    def __init__(self, transitions=False):
        super().__init__()
        self.episodes, self.transitions = [], []
        self.bridge_diag = {}  # the newest /diagnostics status of /sim_bridge
        self.want_transitions = transitions
        self.node.create_subscription(String, 'episodes', lambda m: self.episodes.append(json.loads(m.data)), 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_bridge_diag, 10)
        if transitions:
            self.node.create_subscription(Float64MultiArray, 'transitions',
                                          lambda m: self.transitions.append(unpack_transition(m)),
                                          QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))


    def _on_bridge_diag(self, msg):
        for st in msg.status:
            if st.name == '/sim_bridge':
                self.bridge_diag = {kv.key: kv.value for kv in st.values}


def run_lockstep(ckpt, env_id, seed, logs, env_kwargs=None, node_params=None, bridge_params=None, probe=None):
    """Start policy_node first, then the bridge, so the bridge's first state is answered as soon as seen."""
    policy = Proc('policy_node', {'checkpoint': ckpt, **(node_params or {})}, logs)
    probe = probe or EpisodeProbe()
    probe.wait_for_node()
    assert probe.spin_until(lambda: probe.state() == 'active', 20), policy.text()
    # paused until our subscriptions are matched: short episodes would otherwise end before we listen
    params = {'env': env_id, 'seed': seed, 'mode': 'lockstep', 'start_paused': True, **(bridge_params or {})}
    if env_kwargs:  # a YAML-quoted string, so the JSON object arrives as the string parameter it is
        params['env_kwargs'] = "'%s'" % json.dumps(env_kwargs).replace("'", "''")
    bridge = Proc('sim_bridge', params, logs)
    node = probe.node
    topics = ['episodes'] + (['transitions'] if probe.want_transitions else [])
    assert probe.spin_until(lambda: all(node.count_publishers(t) for t in topics) and node.count_subscribers(
        'effort_controller/commands') >= 2 or not bridge.alive(), 60), bridge.text()
    probe.spin_for(0.5)  # both ends of each match have seen each other
    assert probe.call(node.create_client(Trigger, '/resume'), Trigger.Request(), 30).success
    return policy, bridge, probe


@pytest.mark.parametrize('env_id,kwargs,exact,bridge_joints', [
    ('InvertedPendulum-v5', {}, True, None),
    # the bridge commands in another order (announced on env_spec): policy_node follows it
    ('Hopper-v5', {}, True, ['foot_joint', 'thigh_joint', 'leg_joint']),
    ('Ant-v5', {'include_cfrc_ext_in_observation': False}, False, None),  # floating base: odom
    # 286 of its 348 observation values are on no joint_states/odom field: paired from observation_extras
    ('Humanoid-v5', {}, False, None),
])
def test_episode_return_over_topics_equals_detctl_eval(tmp_path_factory, tmp_path, env_id, kwargs, exact,
                                                       bridge_joints):
    extra = tuple(x for k, v in kwargs.items() for x in ('--set', 'env_kwargs.%s=%s' % (k, json.dumps(v))))
    ckpt = ckpt_for(tmp_path_factory, env_id, extra=extra)
    seed = 7
    want_ret, want_len = detctl_eval(ckpt, seed)
    policy, bridge, probe = run_lockstep(ckpt, env_id, seed, str(tmp_path), kwargs,
                                         bridge_params={'joints': bridge_joints} if bridge_joints else None)
    try:
        assert probe.spin_until(lambda: probe.episodes or not bridge.alive(), 120), bridge.text() + policy.text()
        assert probe.episodes, bridge.text() + policy.text()
        ep = probe.episodes[0]
        assert ep['episode'] == 0 and ep['seed'] == seed
        assert ep['length'] == want_len, (ep, want_len)
        if exact:
            assert ep['return'] == want_ret, (ep['return'], want_ret)
        else:
            assert abs(ep['return'] - want_ret) <= 1e-9 * max(1.0, abs(want_ret)), (ep['return'], want_ret)
        assert 'rejected state' not in policy.text()
        # in steady state every state is answered on its first copy: a pairing stall (a state served only
        # once a republish brings its odom / extras again) would make the bridge republish about once per
        # step. (At start-up a state may wait for discovery of a topic: not counted.)
        probe.bridge_diag.clear()
        assert probe.spin_until(lambda: probe.bridge_diag, 5), 'no /diagnostics from the bridge'
        first = dict(probe.bridge_diag)
        assert probe.spin_until(lambda: int(probe.bridge_diag['steps']) >= int(first['steps']) + 200, 60), \
            probe.bridge_diag
        republished = int(probe.bridge_diag['republished']) - int(first['republished'])
        assert republished <= 5, (republished, first, probe.bridge_diag)
        if bridge_joints:
            assert "commanding in the simulator's announced order %s" % bridge_joints in policy.text()
    finally:
        bridge.stop()
        policy.stop()


def test_hot_reload_mid_episode_no_missed_command_corrupt_refused(tmp_path_factory, tmp_path):
    from policies.actor import load_actor
    from policies.envs import applied_action
    a = ckpt_for(tmp_path_factory, 'Hopper-v5', seed=0)
    b = ckpt_for(tmp_path_factory, 'Hopper-v5', seed=1)
    actor_a, actor_b = load_actor(a), load_actor(b)
    spec = actor_a.manifest['action_spec']
    # no early termination and no step limit: one episode to reload in the middle of, however slowly the
    # reloads go (with Hopper's 1000-step limit a slow host could end it before the new actor had 100 steps)
    probe = EpisodeProbe(transitions=True)
    policy, bridge, probe = run_lockstep(a, 'Hopper-v5', 0, str(tmp_path), {'terminate_when_unhealthy': False},
                                         {'diagnostics_period': 0.2}, {'max_episode_steps': 1_000_000}, probe=probe)
    try:
        assert probe.spin_until(lambda: len(probe.transitions) >= 150 or not bridge.alive(), 60)
        assert len(probe.transitions) >= 150, bridge.text()
        res = probe.set_param('checkpoint', b)
        assert res.successful, res.reason
        assert probe.spin_until(lambda: probe.diag.get('reloads') == '1', 20), policy.text()
        assert probe.diag['checkpoint'] == 'final@%s:%s' % (actor_b.manifest['env_steps'],
                                                             actor_b.manifest['weights_sha256'][:12])
        # a corrupt checkpoint while serving: refused, b keeps serving, the loop never stalls
        corrupt = str(tmp_path / 'corrupt')
        shutil.copytree(a, corrupt)
        with open(os.path.join(corrupt, 'weights.safetensors'), 'r+b') as f:
            f.seek(200)
            f.write(b'\x00' * 64)
        assert probe.set_param('checkpoint', corrupt).successful
        assert probe.spin_until(lambda: probe.diag.get('reload_failures') == '1', 20), probe.diag
        assert probe.call(probe.reload, Trigger.Request()).success  # the reload service: refused as well
        assert probe.spin_until(lambda: probe.diag.get('reload_failures') == '2', 20), probe.diag
        n = len(probe.transitions)
        assert probe.spin_until(lambda: len(probe.transitions) >= n + 100, 60), bridge.text()
        assert not probe.episodes, probe.episodes
    finally:
        bridge_log = bridge.text()
        bridge.stop()
        policy.stop()
        probe.close()
    # the bridge never waited for an answer once running, and never got two answers for one state
    stalls = [int(k) for k in re.findall(r'no command for \S+ at episode \d+ step (\d+)', bridge_log)]
    assert not [k for k in stalls if k > 0] and 'refused:' not in bridge_log, bridge_log
    trs = [t for t in probe.transitions if t['episode'] == 0]
    idx = [t['index'] for t in trs]
    assert idx == list(range(idx[0], idx[0] + len(idx)))  # every step answered once, none missed
    who = []
    for t in trs:
        act = t['action'].tobytes()
        is_a = applied_action(actor_a.act(t['obs']), spec).tobytes() == act
        is_b = applied_action(actor_b.act(t['obs']), spec).tobytes() == act
        assert is_a or is_b, t['index']
        who.append('a' if is_a else 'b')
    switch = ''.join(who)
    assert switch.startswith('a' * 100) and switch.endswith('b' * 100) and 'ba' not in switch, switch
    log = policy.text()
    assert 'hot reload: final@' in log and 'refused' in log


def test_sim_policy_composed_same_return_then_zero_effort_on_sigint(tmp_path_factory, tmp_path):
    """sim_policy: bridge + policy in one process and thread, still over real topics (a probe in another
    process sees them): the same episode return as detctl eval, and zero effort on SIGINT."""
    import signal
    ckpt = ckpt_for(tmp_path_factory, 'Hopper-v5')
    seed = 7
    want_ret, want_len = detctl_eval(ckpt, seed)
    probe = EpisodeProbe()
    proc = Proc('sim_policy', {'checkpoint': ckpt, 'env': 'Hopper-v5', 'seed': seed, 'start_paused': True},
                str(tmp_path))
    try:
        probe.wait_for_node()
        node = probe.node
        assert probe.spin_until(lambda: node.count_publishers('episodes') and node.count_subscribers(
            'effort_controller/commands') >= 2 or not proc.alive(), 60), proc.text()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        probe.spin_for(0.5)
        assert probe.call(node.create_client(Trigger, '/resume'), Trigger.Request(), 30).success
        assert probe.spin_until(lambda: probe.episodes or not proc.alive(), 120), proc.text()
        ep = probe.episodes[0]
        assert (ep['episode'], ep['seed'], ep['length']) == (0, seed, want_len), (ep, want_len)
        assert ep['return'] == want_ret, (ep['return'], want_ret)
        assert probe.commands, 'the commands are on the topic, visible outside the process'
        proc.p.send_signal(signal.SIGINT)
        assert proc.p.wait(20) == 0, proc.text()
        probe.spin_for(0.5)
        assert not probe.commands[-1][1].any() and 'zero effort published (signal 2)' in proc.text()
        assert 'rejected state' not in proc.text()
    finally:
        probe.close()
        proc.stop()
