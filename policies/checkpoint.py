"""Checkpoint directories: weights in safetensors, a JSON manifest, optional resume state. Never pickled.

Writes are atomic: the whole directory is written under a temporary name next to the target and renamed
into place, so a reader sees either the old checkpoint or the new one, never half of one.
"""
import datetime
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

FORMAT = 'detctl-checkpoint'
VERSION = 1
WEIGHTS = 'weights.safetensors'
MANIFEST = 'manifest.json'
PICKLE_MAGIC = (b'\x80', b'PK\x03\x04')  # pickle protocol 2+ / zip (torch.save) headers


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def git_commit(cwd=None):
    try:
        out = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=cwd or os.path.dirname(__file__),
                             capture_output=True, text=True, timeout=5)
        commit = out.stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=cwd or os.path.dirname(__file__), capture_output=True, text=True, timeout=5)
        return commit + ('-dirty' if dirty.stdout.strip() else '') if commit else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance():
    """Fields every manifest carries: how and where it was made."""
    return {
        'command': ' '.join(sys.argv),
        'git_commit': git_commit(),
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'torch': torch.__version__,
    }


def manifest(cfg, networks, observation_spec, action_spec, env_steps, episodes, updates, eval_result, serve,
             resumable=True, **extra):
    """The manifest every algorithm writes: what was trained on what, how far, what to serve, and provenance.
    `extra`: algorithm-specific fields (Atari preprocessing, human scores, timing, ...)."""
    return {
        'algo': cfg['algo'], 'config': cfg, 'env_id': cfg['env_id'], 'env_kwargs': cfg.get('env_kwargs') or {},
        'networks': networks, 'observation_spec': observation_spec, 'action_spec': action_spec,
        'seed': cfg['seed'], 'env_steps': env_steps, 'episodes': episodes, 'updates': updates,
        'eval': eval_result, 'serve': serve, 'resumable': resumable,
        # k, m > 0: the actor's input is the observation, its own last k actions and its last m observations
        # (policies/action_history.py)
        'action_history': int(cfg.get('action_history') or 0),
        'observation_history': int(cfg.get('observation_history') or 0), **extra, **provenance(),
    }


def write_bytes_atomic(path, data):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix='.tmp-' + os.path.basename(path))
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path, obj):
    write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + '\n').encode())


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError('not JSON serialisable: %r' % type(o))


def save_checkpoint(path, tensors, manifest, extra=None):
    """Write checkpoint directory `path` atomically.

    tensors: name -> torch.Tensor (stored contiguous, on CPU).
    manifest: JSON-able dict; format/version/tensors/weights_sha256 are filled in here.
    extra: optional name -> bytes | callable(tmp_path) for resume files (train_state, replay).
    """
    path = os.path.abspath(path)
    parent = os.path.dirname(path)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(dir=parent, prefix='.tmp-' + os.path.basename(path) + '-')
    try:
        flat = {k: v.detach().to('cpu').contiguous() for k, v in tensors.items()}
        save_file(flat, os.path.join(tmp, WEIGHTS))
        manifest = dict(manifest)
        manifest['format'] = FORMAT
        manifest['version'] = VERSION
        manifest['tensors'] = {k: {'shape': list(v.shape), 'dtype': str(v.dtype).replace('torch.', '')}
                               for k, v in flat.items()}
        manifest['weights_sha256'] = sha256_file(os.path.join(tmp, WEIGHTS))
        files = {}
        for name, content in (extra or {}).items():
            target = os.path.join(tmp, name)
            if callable(content):
                content(target)
            else:
                with open(target, 'wb') as f:
                    f.write(content)
            files[name] = sha256_file(target)
        manifest['files'] = files
        with open(os.path.join(tmp, MANIFEST), 'w') as f:
            json.dump(manifest, f, indent=2, sort_keys=True, default=_json_default)
            f.write('\n')
        for name in os.listdir(tmp):
            os.chmod(os.path.join(tmp, name), 0o644)  # mkstemp/mkdtemp default to owner-only
            with open(os.path.join(tmp, name), 'rb') as f:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o755)
        # Swap in: rename the old one aside first so `path` is never missing a manifest mid-swap for long.
        old = None
        if os.path.exists(path):
            old = path + '.old-%d' % os.getpid()
            os.replace(path, old)
        os.replace(tmp, path)
        if old:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _looks_like_safetensors(head, size):
    """A safetensors file starts with its JSON header's length (u64, little endian) and then '{'. Checked
    first: the length's low byte may well be 0x80 (a 640-byte header), which alone would read as pickle."""
    if len(head) < 9:
        return False
    n = int.from_bytes(head[:8], 'little')
    return 2 <= n <= size - 8 and head[8:9] == b'{'


def _refuse_pickle(fname):
    try:
        with open(fname, 'rb') as f:
            head = f.read(9)
        size = os.path.getsize(fname)
    except OSError:
        return
    if _looks_like_safetensors(head, size):
        return
    if head[:1] == PICKLE_MAGIC[0] or head[:4] == PICKLE_MAGIC[1]:
        raise CheckpointError('%s looks like a pickle/torch.save file; detctl never unpickles files '
                              '(re-export it as safetensors)' % fname)


def load_manifest(path):
    if not os.path.isdir(path):
        if os.path.isfile(path):
            _refuse_pickle(path)
            raise CheckpointError('%s is a file, not a checkpoint directory (expected %s + %s inside)'
                                  % (path, MANIFEST, WEIGHTS))
        raise CheckpointError('checkpoint %s does not exist' % path)
    mpath = os.path.join(path, MANIFEST)
    if not os.path.exists(mpath):
        raise CheckpointError('%s is missing (is %s a detctl checkpoint?)' % (mpath, path))
    try:
        with open(mpath) as f:
            manifest = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError('%s is corrupt or truncated: %s' % (mpath, e)) from e
    if not isinstance(manifest, dict) or manifest.get('format') != FORMAT:
        raise CheckpointError('%s is not a %s manifest (format=%r)' % (
            mpath, FORMAT, manifest.get('format') if isinstance(manifest, dict) else None))
    if manifest.get('version') != VERSION:
        raise CheckpointError('%s has version %r; this detctl reads version %d' % (
            mpath, manifest.get('version'), VERSION))
    for key in ('algo', 'tensors', 'weights_sha256', 'networks'):
        if key not in manifest:
            raise CheckpointError('%s lacks required field %r' % (mpath, key))
    return manifest


def check_file(path, name, manifest):
    """Verify resume file `name` against the manifest hash; returns its full path."""
    fname = os.path.join(path, name)
    want = (manifest.get('files') or {}).get(name)
    if want is None or not os.path.exists(fname):
        raise CheckpointError('%s: no %s in this checkpoint' % (path, name))
    if sha256_file(fname) != want:
        raise CheckpointError('%s is corrupt or truncated (sha256 does not match the manifest)' % fname)
    return fname


def load_checkpoint(path):
    """-> (tensors, manifest); validates format, hash, and that shapes match the manifest."""
    manifest = load_manifest(path)
    wpath = os.path.join(path, WEIGHTS)
    if not os.path.exists(wpath):
        raise CheckpointError('%s is missing' % wpath)
    _refuse_pickle(wpath)
    if sha256_file(wpath) != manifest['weights_sha256']:
        raise CheckpointError('%s is corrupt or truncated (sha256 does not match %s)' % (wpath, MANIFEST))
    try:
        tensors = load_file(wpath)
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError('%s is not a readable safetensors file: %s' % (wpath, e)) from e
    declared = manifest['tensors']
    if set(declared) != set(tensors):
        raise CheckpointError('%s holds tensors %s but %s declares %s' % (
            wpath, sorted(tensors), MANIFEST, sorted(declared)))
    for k, t in tensors.items():
        if list(t.shape) != list(declared[k]['shape']):
            raise CheckpointError('%s: tensor %r has shape %s, manifest says %s' % (
                wpath, k, list(t.shape), declared[k]['shape']))
    return tensors, manifest


def state_dict_prefixed(prefix, module):
    return {prefix + '.' + k: v for k, v in module.state_dict().items()}


def load_module_from(tensors, prefix, module, source='checkpoint'):
    """Load `module`'s parameters from tensors named '<prefix>.<param>'; clear error on mismatch."""
    sd = {k[len(prefix) + 1:]: v for k, v in tensors.items() if k.startswith(prefix + '.')}
    want = module.state_dict()
    if set(sd) != set(want):
        raise CheckpointError('%s: %r parameters %s do not match the network %s' % (
            source, prefix, sorted(sd), sorted(want)))
    for k, v in sd.items():
        if v.shape != want[k].shape:
            raise CheckpointError('%s: %s.%s has shape %s, network expects %s' % (
                source, prefix, k, list(v.shape), list(want[k].shape)))
    module.load_state_dict(sd)
    return module


def optimizer_state(opt, name):
    """Adam state as flat tensors + JSON-able scalars (never pickled)."""
    sd = opt.state_dict()
    tensors, meta = {}, {'param_groups': sd['param_groups'], 'steps': {}}
    for pid, st in sd['state'].items():
        for k, v in st.items():
            if k == 'step':
                meta['steps'][str(pid)] = float(v)
            else:
                tensors['%s.%s.%s' % (name, pid, k)] = v
    return tensors, meta


def load_optimizer_state(opt, name, tensors, meta):
    state = {}
    for pid, step in meta['steps'].items():
        st = {'step': torch.tensor(step)}
        for k in ('exp_avg', 'exp_avg_sq', 'square_avg'):
            key = '%s.%s.%s' % (name, pid, k)
            if key in tensors:
                st[k] = tensors[key]
        state[int(pid)] = st
    # The checkpoint gives the moments and step counts; this optimiser keeps its own settings (lr, betas, eps,
    # weight decay: the resumed run's config, with any --set given to the resume) and implementation (fused,
    # foreach), whoever saved the state. torch's load_state_dict alone would bring back the saved settings and
    # silently ignore e.g. `--set lr=...` on a resume.
    own = [{k: v for k, v in g.items() if k != 'params'} for g in opt.param_groups]
    opt.load_state_dict({'state': state, 'param_groups': meta['param_groups']})
    for group, keep in zip(opt.param_groups, own):
        group.update(keep)


def json_array(obj):
    """A JSON-able object (an RNG state) as a uint8 array, for safetensors and npz files (never pickled)."""
    return np.frombuffer(json.dumps(obj).encode(), dtype=np.uint8)


def array_json(a):
    """Inverse of json_array. Replays written before RNG states were JSON hold a Python literal instead."""
    text = bytes(np.asarray(a)).decode()
    try:
        return json.loads(text)
    except ValueError:
        import ast
        return ast.literal_eval(text)


def json_tensor(obj):
    return torch.from_numpy(json_array(obj).copy())


def tensor_json(t):
    return array_json(t.numpy())


def rng_state_tensors(np_rng, env=None):
    """torch, numpy and (where an env is given) the env's RNG states, as tensors for train_state.safetensors,
    with the running observation std a domain-randomised env scales its observation noise by."""
    out = {'torch_rng': torch.get_rng_state(), 'numpy_rng': json_tensor(np_rng.bit_generator.state)}
    if env is not None:  # None: online learning (trainer_node), the env lives in the sim bridge
        out['env_rng'] = json_tensor(env.unwrapped.np_random.bit_generator.state)
        randomization = _randomization(env)
        if randomization is not None:
            out['obs_running_std'] = torch.from_numpy(randomization.running.state_array())
    return out


def _randomization(env):
    from policies.randomization import find_randomization   # imported here: only training envs need it
    return find_randomization(env)


def restore_rng_states(tensors, np_rng, env=None):
    """Inverse of rng_state_tensors (a checkpoint written before the running std was kept restarts it)."""
    torch.set_rng_state(tensors['torch_rng'])
    np_rng.bit_generator.state = tensor_json(tensors['numpy_rng'])
    if env is not None:
        randomization = _randomization(env)
        if randomization is not None and 'obs_running_std' in tensors:
            try:
                randomization.running.load_state_array(tensors['obs_running_std'].numpy())
            except ValueError as e:
                raise CheckpointError('train_state.safetensors: %s' % e) from e
        env.unwrapped.np_random.bit_generator.state = tensor_json(tensors['env_rng'])
