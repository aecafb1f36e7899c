"""Resume from a periodic checkpoint reproduces the uninterrupted run exactly (weights, optimiser, RNG, replay)."""
import json
import os
import shutil

import torch

from policies import ddpg
from policies.checkpoint import load_checkpoint, load_manifest
from policies.config import load_config


def _cfg(tmp, name, total, resume=None, sets=()):
    cfg = load_config('td3', 'InvertedPendulum-v5', sets=[
        'hidden=[32,32]', 'learning_starts=300', 'batch_size=32', 'eval_every=100000', 'eval_episodes=2',
        'checkpoint_every=600', 'tensorboard=false', 'log_every=100', *sets])
    cfg.update(total_steps=total, run_dir=os.path.join(tmp, name), resume=resume, progress=False, command='test')
    return cfg


def test_resume_continues_as_if_never_stopped(tmp_path, capsys):
    tmp = str(tmp_path)
    final_a = ddpg.train(_cfg(tmp, 'a', 1500))
    latest = os.path.join(tmp, 'a', 'checkpoints', 'latest')
    m = load_manifest(latest)
    assert 1200 <= m['env_steps'] < 1500, m['env_steps']
    assert 'replay.npz' in m['files'] and 'train_state.safetensors' in m['files']
    snap = os.path.join(tmp, 'snap')
    shutil.copytree(latest, snap)

    capsys.readouterr()
    final_b = ddpg.train(_cfg(tmp, 'b', 1500, resume=snap))
    # the closing line counts the steps this process ran, not the run's total over this process's seconds
    assert ' %d steps in ' % (1500 - m['env_steps']) in capsys.readouterr().out
    ta, ma = load_checkpoint(final_a)
    tb, mb = load_checkpoint(final_b)
    assert ma['updates'] == mb['updates'] and ma['env_steps'] == mb['env_steps'] == 1500
    assert set(ta) == set(tb)
    for k in ta:
        assert torch.equal(ta[k], tb[k]), k
    assert ma['eval']['mean'] == mb['eval']['mean']
    # the resumed process's wall-clock column continues from the checkpoint's training seconds
    from policies.logger import read_csv
    wall0 = json.load(open(os.path.join(snap, 'train_state.json')))['wall_s']
    rows = read_csv(os.path.join(tmp, 'b', 'episodes.csv'))
    assert wall0 > 0 and float(rows[0]['wall_s']) >= wall0, (wall0, rows[0])


def test_resume_with_randomised_observation_noise_is_exact(tmp_path):
    """The running std that the training env's observation noise is scaled by comes back with the checkpoint."""
    tmp, noise = str(tmp_path), ['randomize={obs_noise: [0.05, 0.2]}']
    final_a = ddpg.train(_cfg(tmp, 'a', 1500, sets=noise))
    snap = os.path.join(tmp, 'snap')
    shutil.copytree(os.path.join(tmp, 'a', 'checkpoints', 'latest'), snap)
    final_b = ddpg.train(_cfg(tmp, 'b', 1500, resume=snap, sets=noise))
    ta, tb = load_checkpoint(final_a)[0], load_checkpoint(final_b)[0]
    assert all(torch.equal(ta[k], tb[k]) for k in ta)


def test_resumed_run_drops_the_interrupted_rows_past_its_checkpoint(tmp_path):
    """Rows an interrupted process wrote after its last checkpoint are redone by the resumed run: kept once."""
    from policies.logger import CsvLog, RunLogger, read_csv
    log = CsvLog(str(tmp_path / 'evals.csv'))
    for step in (5000, 10000, 15000, 20000):
        log.write({'step': step, 'mean': step / 1000})
    log.close()
    RunLogger(str(tmp_path), {}, 30000, tensorboard=False, progress=False, start_step=15000).close()
    assert [r['step'] for r in read_csv(str(tmp_path / 'evals.csv'))] == ['5000', '10000', '15000']
    RunLogger(str(tmp_path), {}, 30000, tensorboard=False, progress=False, start_step=12345).close()
    assert [r['step'] for r in read_csv(str(tmp_path / 'evals.csv'))] == ['5000', '10000']
    RunLogger(str(tmp_path), {}, 30000, tensorboard=False, progress=False, start_step=0).close()  # fresh: as is
    assert len(read_csv(str(tmp_path / 'evals.csv'))) == 2


def test_resumed_run_hides_the_interrupted_tensorboard_events_past_its_checkpoint(tmp_path):
    """TensorBoard (its own event loader) shows each step once: the interrupted process's events after the
    checkpoint are purged when the resumed run starts writing."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from policies.logger import RunLogger
    first = RunLogger(str(tmp_path), {}, 100, progress=False)
    for step in range(10, 90, 10):  # interrupted at 80, last checkpoint at 50
        first.scalars(step, critic_loss=1.0)
    first.close()
    resumed = RunLogger(str(tmp_path), {}, 100, progress=False, start_step=50)
    for step in range(60, 110, 10):
        resumed.scalars(step, critic_loss=2.0)
    resumed.close()
    acc = EventAccumulator(str(tmp_path / 'tb'))
    acc.Reload()
    events = acc.Scalars('train/critic_loss')
    assert [e.step for e in events] == list(range(10, 110, 10))
    assert [e.value for e in events] == [1.0] * 5 + [2.0] * 5


def test_resume_without_replay_refills_before_updating(tmp_path, capsys):
    """save_replay: false leaves the buffer empty on resume: learning_starts steps of the current actor come
    first (no update on a handful of fresh transitions, no sampling from an empty buffer)."""
    tmp = str(tmp_path)
    cfg = _cfg(tmp, 'a', 900)
    cfg['save_replay'] = False
    ddpg.train(cfg)
    latest = os.path.join(tmp, 'a', 'checkpoints', 'latest')
    m = load_manifest(latest)
    assert 'replay.npz' not in m['files'] and 600 <= m['env_steps'] < 900
    cfg = _cfg(tmp, 'b', 1200, resume=latest)
    cfg['save_replay'] = False
    final = ddpg.train(cfg)
    assert 'holds no replay: refilling it with 300 steps' in capsys.readouterr().err
    f = load_manifest(final)
    # updates resume once 300 transitions are back: one per step from there (train_every 1)
    assert f['updates'] - m['updates'] == 1200 - m['env_steps'] - 299, (f['updates'], m['updates'])


def test_dqn_resume_without_replay_refills_before_updating(tmp_path, capsys):
    from policies import dqn

    def cfg(name, total, resume=None):
        c = load_config('dqn', 'CartPole-v1', sets=['learning_starts=200', 'batch_size=16', 'train_every=1',
                                                    'gradient_steps=1',
                                                    'eval_every=0', 'eval_episodes=0', 'checkpoint_every=300',
                                                    'tensorboard=false', 'save_replay=false'])
        c.update(total_steps=total, run_dir=os.path.join(str(tmp_path), name), resume=resume, progress=False,
                 command='test')
        return c
    dqn.train(cfg('a', 700))
    latest = os.path.join(str(tmp_path), 'a', 'checkpoints', 'latest')
    m = load_manifest(latest)
    assert 'replay.npz' not in m['files']
    final = dqn.train(cfg('b', m['env_steps'] + 500, resume=latest))
    assert 'holds no replay: refilling it with 200 steps' in capsys.readouterr().out
    f = load_manifest(final)
    assert f['updates'] - m['updates'] == 500 - 200 + 1, (f['updates'], m['updates'])
