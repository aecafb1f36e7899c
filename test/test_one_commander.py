"""One commander per bridge: a rogue second publisher of random efforts on effort_controller/commands changes
neither a lockstep episode (bit for bit equal to `detctl eval`) nor a realtime one (none of its efforts is
ever applied; the return stays the offline one within noise). Real sim_bridge and policy_node processes, the
shipped Hopper actor, a rogue publisher in the test's own rclpy node.
"""
import os

import gymnasium as gym
import numpy as np
import pytest
import torch
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from policy_node_harness import QOS, Proc
from test_policy_node_lockstep import EpisodeProbe, detctl_eval

torch.set_num_threads(1)
pytestmark = pytest.mark.timeout(300)
ACTOR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'results', 'actors', 'Hopper-v5')


def start_with_rogue(tmp_path, bridge_params, node_params=None):
    """policy_node, then a paused bridge; once the bridge names policy_node its commander, a rogue publisher
    starts sending random efforts at 200 Hz; then the bridge is resumed."""
    policy = Proc('policy_node', {'checkpoint': ACTOR, **(node_params or {})}, str(tmp_path))
    probe = EpisodeProbe(transitions=True)
    probe.wait_for_node()
    assert probe.spin_until(lambda: probe.state() == 'active', 30), policy.text()
    bridge = Proc('sim_bridge', {'env': 'Hopper-v5', 'start_paused': True, 'diagnostics_period': 0.2,
                                 **bridge_params}, str(tmp_path))
    node = probe.node
    assert probe.spin_until(lambda: probe.bridge_diag.get('commander') == '/policy_node' or not bridge.alive(), 60), \
        bridge.text()
    rng = np.random.default_rng(0)
    rogue = node.create_publisher(Float64MultiArray, 'effort_controller/commands', QOS)
    sent = []

    def attack():
        efforts = rng.uniform(-200.0, 200.0, 3)
        sent.append(efforts / 200.0)  # as ctrl (gear 200): what the bridge would apply
        rogue.publish(Float64MultiArray(data=efforts.tolist()))
    node.create_timer(0.005, attack)
    assert probe.spin_until(lambda: rogue.get_subscription_count() >= 1 and len(sent) > 20, 20)
    probe.spin_for(0.5)  # the bridge has seen the rogue on the graph and refuses it
    assert probe.call(node.create_client(Trigger, '/resume'), Trigger.Request(), 30).success
    return policy, bridge, probe, sent


def check_refused(bridge, probe, sent):
    probe.bridge_diag.clear()
    assert probe.spin_until(lambda: probe.bridge_diag, 5)
    assert int(probe.bridge_diag['other_commander']) > 20 and probe.bridge_diag['commander'] == '/policy_node'
    assert int(probe.bridge_diag['publisher_identity']) == 1
    rogue = {np.round(s, 12).tobytes() for s in sent}
    applied = [np.round(t['action'], 12).tobytes() for t in probe.transitions]
    assert not rogue.intersection(applied), 'a rogue effort was applied'
    log = bridge.text()
    assert log.count('refusing effort commands from /probe') == 1, log


def test_a_rogue_commander_changes_no_bit_of_a_lockstep_episode(tmp_path):
    seed = 0
    want_ret, want_len = detctl_eval(ACTOR, seed)
    policy, bridge, probe, sent = start_with_rogue(tmp_path, {'mode': 'lockstep', 'seed': seed})
    try:
        assert probe.spin_until(lambda: probe.episodes or not bridge.alive(), 120), bridge.text()
        ep = probe.episodes[0]
        assert (ep['seed'], ep['length']) == (seed, want_len) and ep['return'] == want_ret, (ep, want_ret)
        check_refused(bridge, probe, sent)
    finally:
        bridge.stop()
        policy.stop()
        probe.close()


def test_a_rogue_commander_is_never_applied_in_realtime(tmp_path):
    """Realtime at a fifth of Hopper's speed (each step still simulates dt; 40 ms of wall time to answer), so
    on a loaded machine the policy's answer lands in the step after its state as offline."""
    from policies.actor import load_actor
    from policies.envs import applied_action
    seed, steps = 0, 200
    actor = load_actor(ACTOR)
    env = gym.make('Hopper-v5', max_episode_steps=steps)
    obs, _ = env.reset(seed=seed)
    want, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(applied_action(actor.act(obs), actor.manifest['action_spec']))
        want, done = want + r, term or trunc
    policy, bridge, probe, sent = start_with_rogue(tmp_path, {'mode': 'realtime', 'seed': seed,
                                                              'control_period': 0.04, 'max_episode_steps': steps})
    try:
        assert probe.spin_until(lambda: probe.episodes or not bridge.alive(), 60), bridge.text()
        ep = probe.episodes[0]
        assert ep['seed'] == seed and ep['uncommanded_steps'] == 0, ep
        assert abs(ep['return'] - want) <= 0.05 * abs(want), (ep['return'], want)
        check_refused(bridge, probe, sent)
    finally:
        bridge.stop()
        policy.stop()
        probe.close()
