"""`detctl export CHECKPOINT --onnx` and the onnxruntime actor: tolerance against torch, stale exports refused,
and the bit-identical fast forward policy_node uses against DeterministicActor."""
import os
import shutil
import subprocess

import numpy as np
import pytest
import torch

from policy_node_harness import BIN, ckpt_for

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def ckpt(tmp_path_factory):
    return ckpt_for(tmp_path_factory, 'Hopper-v5')


def test_cli_exports_and_measures_tolerance(ckpt, tmp_path):
    out = str(tmp_path / 'hopper.onnx')
    res = subprocess.run([os.path.join(BIN, 'detctl'), 'export', ckpt, '--onnx', '--out', out, '--check', '300'],
                         capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert res.returncode == 0, res.stderr
    assert out in res.stdout and 'max abs diff' in res.stdout
    worst = float(res.stdout.split('max abs diff')[1].split(',')[0])
    assert 0 <= worst <= 1e-6  # float32 rounding, not a different function
    from policies.actor import load_actor
    from policies.export import load_onnx_actor
    ref, ort_actor = load_actor(ckpt), load_onnx_actor(ckpt, out)
    obs = np.random.default_rng(3).normal(size=(50, ref.obs_dim))
    np.testing.assert_allclose([ort_actor.act(o) for o in obs], [ref.act(o) for o in obs], rtol=0, atol=1e-6)


def test_stale_or_missing_export_is_refused(ckpt, tmp_path_factory, tmp_path):
    from policies.checkpoint import CheckpointError
    from policies.export import export_onnx, load_onnx_actor
    other = ckpt_for(tmp_path_factory, 'Hopper-v5', seed=1)
    copy = str(tmp_path / 'copy')
    shutil.copytree(other, copy)
    if os.path.exists(os.path.join(copy, 'actor.onnx')):
        os.unlink(os.path.join(copy, 'actor.onnx'))
    with pytest.raises(CheckpointError, match='detctl export'):
        load_onnx_actor(copy)
    export_onnx(ckpt, os.path.join(copy, 'actor.onnx'))  # exported from other weights
    with pytest.raises(CheckpointError, match='exported from other weights'):
        load_onnx_actor(copy)


def test_numpy_forward_matches_torch_and_repeats_bytes(ckpt):
    """DeterministicActor.act runs Actor MLPs as float32 numpy: within float32 rounding of the torch module,
    the same bytes on every call, NaN propagated (so the node refuses it); other networks use torch."""
    from policies.actor import load_actor
    ref = load_actor(ckpt)
    assert ref.plan is not None
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(300, ref.obs_dim)) * rng.choice([0.01, 1.0, 100.0], (300, 1))
    with torch.no_grad():
        want = ref.network(torch.as_tensor(obs, dtype=torch.float32)).double().numpy()
    got = np.array([ref.act(o) for o in obs])
    assert np.abs(got - want).max() <= 1e-5 * np.abs(ref.network.action_scale.numpy()).max()
    assert all(ref.act(o).tobytes() == g.tobytes() for o, g in zip(obs, got))
    assert np.isnan(ref.act(np.full(ref.obs_dim, np.nan))).all()
    ref.network.net[1] = torch.nn.ELU()   # a shape the numpy plan does not cover: torch serves it
    other = type(ref)(ref.network, ref.action_spec, ref.manifest)
    assert other.plan is None and np.isfinite(other.act(obs[0])).all()
