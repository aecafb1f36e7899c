"""Checkpoint round trip and refusal of corrupt, truncated, foreign, mis-shaped and pickled files."""
import json
import os
import pickle
import shutil

import numpy as np
import pytest
import torch

from policies.actor import load_actor
from policies.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from policies.networks import Actor, actor_spec


def _make(tmp_path, name='ck', seed=0, hidden=(8, 8), env_id='X'):
    torch.manual_seed(seed)
    actor = Actor(5, 2, hidden, [-2.0, -1.0], [2.0, 1.0])
    tensors = {'actor.' + k: v for k, v in actor.state_dict().items()}
    manifest = {'algo': 'td3', 'networks': {'actor': actor_spec(5, 2, hidden, [-2.0, -1.0], [2.0, 1.0])},
                'action_spec': {'low': [-2.0, -1.0], 'high': [2.0, 1.0], 'gear': None}, 'env_id': env_id,
                'env_steps': 1000 * (seed + 1)}
    path = str(tmp_path / name)
    save_checkpoint(path, tensors, manifest, extra={'train_state.json': b'{}'})
    return path, actor


def test_round_trip_gives_identical_actions(tmp_path):
    from policies.actor import DeterministicActor
    path, actor = _make(tmp_path)
    served = load_actor(path)
    in_process = DeterministicActor(actor)   # the same serving forward on the weights before saving
    obs = np.random.default_rng(0).normal(size=(20, 5))
    for o in obs:
        with torch.no_grad():
            module = actor(torch.as_tensor(o, dtype=torch.float32)[None])[0].numpy().astype(np.float64)
        got = served.act(o)
        assert got.dtype == np.float64 and got.tobytes() == in_process.act(o).tobytes()
        np.testing.assert_allclose(got, module, rtol=0, atol=1e-6)   # float32 rounding of another sum order
    assert set(os.listdir(path)) == {'weights.safetensors', 'manifest.json', 'train_state.json'}


def test_overwrite_is_atomic_and_leaves_no_temp_dirs(tmp_path):
    path, _ = _make(tmp_path)
    path2, _ = _make(tmp_path)  # same name: replaces
    assert path == path2
    assert sorted(os.listdir(tmp_path)) == ['ck']
    load_checkpoint(path)


def test_corrupt_manifest_is_refused(tmp_path):
    path, _ = _make(tmp_path)
    with open(os.path.join(path, 'manifest.json'), 'r+') as f:
        f.truncate(40)
    with pytest.raises(CheckpointError, match='manifest.json is corrupt or truncated'):
        load_actor(path)


def test_truncated_weights_are_refused(tmp_path):
    path, _ = _make(tmp_path)
    w = os.path.join(path, 'weights.safetensors')
    size = os.path.getsize(w)
    with open(w, 'r+b') as f:
        f.truncate(size // 2)
    with pytest.raises(CheckpointError, match='weights.safetensors is corrupt or truncated'):
        load_actor(path)


def test_wrong_shapes_are_refused(tmp_path):
    path, _ = _make(tmp_path)
    m = json.load(open(os.path.join(path, 'manifest.json')))
    m['networks']['actor']['hidden'] = [16, 8]
    json.dump(m, open(os.path.join(path, 'manifest.json'), 'w'))
    with pytest.raises(CheckpointError, match='shape'):
        load_actor(path)


def test_foreign_manifest_is_refused(tmp_path):
    path, _ = _make(tmp_path)
    json.dump({'hello': 1}, open(os.path.join(path, 'manifest.json'), 'w'))
    with pytest.raises(CheckpointError, match='not a detctl-checkpoint manifest'):
        load_actor(path)


def test_pickle_files_are_refused_without_unpickling(tmp_path):
    marker = tmp_path / 'pwned'

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), 'w'))

    p = tmp_path / 'model.pt'
    p.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(CheckpointError, match='pickle'):
        load_actor(str(p))
    # A pickle placed where the weights should be is refused too, and never executed.
    path, _ = _make(tmp_path)
    shutil.copy(p, os.path.join(path, 'weights.safetensors'))
    with pytest.raises(CheckpointError, match='pickle'):
        load_actor(path)
    torch_file = tmp_path / 'ts.pt'
    torch.save({'a': torch.zeros(2)}, str(torch_file))
    with pytest.raises(CheckpointError, match='pickle'):
        load_actor(str(torch_file))
    assert not marker.exists()


def test_safetensors_whose_header_length_starts_with_the_pickle_byte_load(tmp_path):
    # A 640-byte header is stored as 80 02 00 .. 00: its first byte is pickle's PROTO opcode. Such files (a
    # DDPG Humanoid checkpoint was one) must not be refused as pickles.
    from safetensors.torch import load_file, save_file
    from policies.checkpoint import _refuse_pickle
    f = str(tmp_path / 'w.safetensors')
    for k in range(1, 400):
        save_file({'w' * k: torch.zeros(3)}, f)
        with open(f, 'rb') as fh:
            if fh.read(1) == b'\x80':
                break
    else:
        raise AssertionError('no header length with low byte 0x80 found')
    _refuse_pickle(f)  # no error
    assert load_file(f)['w' * k].shape == (3,)


def test_missing_checkpoint_is_clear(tmp_path):
    with pytest.raises(CheckpointError, match='does not exist'):
        load_actor(str(tmp_path / 'nope'))


def test_shipped_actor_is_actor_only_and_acts_identically(tmp_path):
    from policies.ship import ship_actor
    path, actor = _make(tmp_path)
    out = ship_actor(path, str(tmp_path / 'shipped'))
    tensors, manifest = load_checkpoint(out)
    assert all(k.startswith('actor.') for k in tensors) and not manifest['resumable']
    assert manifest['shipped_from']['weights_sha256'] == load_checkpoint(path)[1]['weights_sha256']
    obs = np.linspace(-1, 1, 5)
    assert load_actor(out).act(obs).tobytes() == load_actor(path).act(obs).tobytes()
    assert oct(os.stat(os.path.join(out, 'weights.safetensors')).st_mode & 0o777) == '0o644'


def test_shipping_several_checkpoints_averages_their_actors_weights(tmp_path):
    from policies.ship import ship_actor
    (a, actor_a), (b, actor_b) = _make(tmp_path, 'a', seed=0), _make(tmp_path, 'b', seed=1)
    out = ship_actor([a, b], str(tmp_path / 'soup'))
    tensors, manifest = load_checkpoint(out)
    want = {'actor.' + k: ((va.double() + actor_b.state_dict()[k].double()) / 2).float()
            for k, va in actor_a.state_dict().items()}
    assert set(tensors) == set(want) and all(torch.equal(tensors[k], want[k]) for k in want)
    assert not torch.equal(tensors['actor.net.0.weight'], actor_a.state_dict()['net.0.weight'])
    assert [s['weights_sha256'] for s in manifest['averaged_from']] == [
        load_checkpoint(p)[1]['weights_sha256'] for p in (a, b)]
    assert [s['env_steps'] for s in manifest['averaged_from']] == [1000, 2000]
    assert manifest['env_steps'] == 2000 and manifest['eval'] is None and not manifest['resumable']
    assert 'shipped_from' not in manifest   # it names one source; averaged_from names them all
    # it serves like any shipped actor, and one checkpoint averaged with itself is that checkpoint
    obs = np.linspace(-1, 1, 5)
    assert load_actor(out).act(obs).shape == (2,)
    same = ship_actor([a, a, a], str(tmp_path / 'same'))
    assert load_actor(same).act(obs).tobytes() == load_actor(a).act(obs).tobytes()


@pytest.mark.parametrize('other, why', [({'hidden': (8, 4)}, 'served networks differ'),
                                        ({'env_id': 'Y'}, 'env_id differ')])
def test_averaging_refuses_checkpoints_of_different_actors(tmp_path, other, why):
    from policies.ship import ship_actor
    a, _ = _make(tmp_path, 'a')
    b, _ = _make(tmp_path, 'b', seed=1, **other)
    with pytest.raises(CheckpointError, match=why):
        ship_actor([a, b], str(tmp_path / 'soup'))
    assert not os.path.exists(tmp_path / 'soup')


def test_shipping_never_writes_over_a_source_or_a_resumable_checkpoint(tmp_path):
    from policies.ship import ship_actor
    (a, _), (b, _), (c, _) = (_make(tmp_path, n, seed=i) for i, n in enumerate('abc'))
    before = load_checkpoint(c)[1]['weights_sha256']
    with pytest.raises(CheckpointError, match='one of the checkpoints'):
        ship_actor([a, b, c], c)            # `detctl ship a b c`: OUT forgotten
    full = str(tmp_path / 'full')
    save_checkpoint(full, load_checkpoint(a)[0], dict(load_checkpoint(a)[1], resumable=True))
    with pytest.raises(CheckpointError, match='resumable'):
        ship_actor([a, b], full)
    assert load_checkpoint(c)[1]['weights_sha256'] == before and load_checkpoint(full)[1]['resumable']


def test_progress_lines_report_the_rate_over_the_whole_interval(tmp_path, monkeypatch, capsys):
    # In logs (no tty) a line every 30 s: its rate must cover those 30 s, not the last 0.5 s (an evaluation
    # that just paused training would otherwise show as a tenth of the real rate).
    from policies import logger as L
    clock = [1000.0]
    monkeypatch.setattr(L.time, 'time', lambda: clock[0])
    log = L.RunLogger(str(tmp_path), {'algo': 'td3'}, total_steps=10 ** 6, tensorboard=False, progress=False)
    step = 0
    for _ in range(290):      # 29 s of training at 100 steps/s ...
        clock[0] += 0.1
        step += 10
        log.progress(step, step)
    clock[0] += 1.5           # ... then a 1.5 s evaluation without steps
    log.progress(step + 1, step + 1)
    log.close()
    line = [x for x in capsys.readouterr().err.splitlines() if x.startswith('[progress]')][-1]
    assert ' 95 steps/s' in line, line  # 2901 steps in 30.5 s; the last window alone would say 1 step/s
    # a resumed run (checkpoint at 50k steps, 40k updates): its first line's rates are of this process only
    clock[0] = 5000.0
    log = L.RunLogger(str(tmp_path), {'algo': 'td3'}, total_steps=10 ** 6, tensorboard=False, progress=False,
                      start_step=50_000, start_updates=40_000)
    clock[0] += 31.0
    log.progress(53_100, 43_100)
    log.close()
    line = [x for x in capsys.readouterr().err.splitlines() if x.startswith('[progress]')][-1]
    assert ' 100 steps/s 100 upd/s' in line, line  # not (43100 - 0) / 31 = 1390 upd/s


def test_resumed_optimiser_keeps_the_moments_but_its_own_settings():
    # `--set lr=...` on a resume must take effect: the checkpoint supplies Adam's state, not its settings
    from policies.checkpoint import load_optimizer_state, optimizer_state
    torch.manual_seed(0)
    w = torch.nn.Parameter(torch.randn(3, 2))
    saved = torch.optim.Adam([w], lr=1e-3, eps=1e-8)
    (w ** 2).sum().backward()
    saved.step()
    tensors, meta = optimizer_state(saved, 'opt')
    resumed = torch.optim.Adam([w], lr=2.5e-4, eps=1e-5)
    load_optimizer_state(resumed, 'opt', tensors, meta)
    group = resumed.param_groups[0]
    assert group['lr'] == 2.5e-4 and group['eps'] == 1e-5 and group['params'] == [w]
    st = resumed.state[w]
    assert float(st['step']) == 1.0
    assert torch.equal(st['exp_avg'], saved.state[w]['exp_avg'])
    assert torch.equal(st['exp_avg_sq'], saved.state[w]['exp_avg_sq'])
