"""A TD7 policy (state encoder + actor) is served like any actor: `detctl eval`, policy_node over topics in
lockstep (bit for bit against `detctl eval`), the onnxruntime backend (within float32 rounding), and
`detctl export --onnx`."""
import os
import signal

import gymnasium as gym
import numpy as np
import pytest
import torch

from policy_node_harness import Probe, Proc, ckpt_for
from test_policy_node_lockstep import detctl_eval, run_lockstep

torch.set_num_threads(1)
SEC = 1_000_000_000


@pytest.fixture(scope='module')
def ckpt(tmp_path_factory):
    return ckpt_for(tmp_path_factory, 'Hopper-v5', algo='td7')


def test_td7_checkpoint_serves_its_encoder_and_actor_only(ckpt):
    from policies.actor import load_actor
    actor = load_actor(ckpt)
    assert actor.manifest['algo'] == 'td7' and actor.manifest['serve']['network'] == 'policy'
    assert actor.td7_plan is not None and actor.network.encoder is not None
    with torch.no_grad():
        obs = np.linspace(-1, 1, 11)
        want = actor.network(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()
    np.testing.assert_allclose(actor.act(obs), want, rtol=0, atol=1e-6)


def test_td7_episode_over_topics_equals_detctl_eval(ckpt, tmp_path):
    seed = 3
    want_ret, want_len = detctl_eval(ckpt, seed)
    policy, bridge, probe = run_lockstep(ckpt, 'Hopper-v5', seed, str(tmp_path))
    try:
        assert probe.spin_until(lambda: probe.episodes or not bridge.alive(), 120), bridge.text() + policy.text()
        ep = probe.episodes[0]
        assert ep['seed'] == seed and ep['length'] == want_len, (ep, want_len)
        assert ep['return'] == want_ret, (ep['return'], want_ret)
    finally:
        bridge.stop()
        policy.stop()


def test_td7_onnx_backend_within_float32_rounding(ckpt, tmp_path):
    from policies.actor import load_actor
    from policies.export import export_onnx
    from sim_bridge.spec import ActionMap
    export_onnx(ckpt, os.path.join(ckpt, 'actor.onnx'))
    actor = load_actor(ckpt)
    amap = ActionMap(actor.manifest['action_spec'])
    env = gym.make('Hopper-v5')
    obs, _ = env.reset(seed=11)
    u = env.unwrapped
    names = ['rootx', 'rootz', 'rooty', 'thigh_joint', 'leg_joint', 'foot_joint']
    want = np.clip(amap.ctrl_to_effort(actor.act(obs)), amap.effort_lo, amap.effort_hi)
    proc = Proc('policy_node', {'checkpoint': ckpt, 'backend': 'onnx', 'soft_start': 'never'}, str(tmp_path),
                name='td7_onnx', ros_args=['-r', '__ns:=/td7onnx'])
    probe = Probe('probe_td7onnx', node='/td7onnx/policy_node', ns='/td7onnx/')
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: probe.state() == 'active', 20), proc.text()
        cmd = probe.send_state(1 * SEC, names, u.data.qpos.copy(), u.data.qvel.copy())
        assert cmd is not None, proc.text()
        gear = np.asarray(actor.manifest['action_spec']['gear'])
        np.testing.assert_allclose(cmd, want, rtol=0, atol=1e-6 * gear.max())
    finally:
        probe.close()
        proc.stop(signal.SIGKILL)
