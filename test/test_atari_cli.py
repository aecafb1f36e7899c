"""End to end through the CLI on the real ALE: a short Pong run (Dueling Double DQN, Nature CNN, frame replay)
trains, checkpoints, resumes, and evaluates with the same preprocessing; RAM VideoPinball and A3C on pixels
run the same way. Short budgets: this checks the plumbing, not the score."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from policies import dqn
from policies.checkpoint import load_checkpoint, load_manifest

BIN = os.path.dirname(sys.executable)
COMMON = ['--no-progress', '--set', 'tensorboard=false', '--set', 'eval_every=0', '--set', 'eval_episodes=1',
          '--set', 'eval_max_steps=300']


def _detctl(*args, timeout=600):
    r = subprocess.run([os.path.join(BIN, 'detctl'), *args], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-4000:])
    return r


@pytest.fixture(scope='module')
def pong_run(tmp_path_factory):
    run = str(tmp_path_factory.mktemp('pong') / 'run')
    r = _detctl('train', '--algo', 'dddqn', '--env', 'PongNoFrameskip-v4', '--run-dir', run, '--total-steps', '1500',
                '--set', 'learning_starts=1000', '--set', 'buffer_size=20000', '--set', 'checkpoint_every=500',
                '--set', 'save_replay=true', '--set', 'target_update_every=250', *COMMON)
    return run, r.stdout


def test_pong_trains_and_checkpoints_with_preprocessing(pong_run):
    run, out = pong_run
    assert '[frame_replay]' in out and 'GiB at capacity' in out  # the buffer prints its real size
    m = load_manifest(os.path.join(run, 'final'))
    assert m['algo'] == 'dddqn' and m['config']['double'] and m['config']['dueling']
    assert m['env_steps'] == 1500 and m['updates'] == (1500 - 1000) // 4
    assert m['preprocessing']['kind'] == 'atari-pixels' and m['preprocessing']['frame_stack'] == 4
    assert m['observation_spec']['shape'] == [4, 84, 84] and m['observation_spec']['dtype'] == 'uint8'
    assert m['action_spec']['meanings'][:2] == ['NOOP', 'FIRE']
    assert m['human_scores']['seed_human'] == -4.5
    assert 'replay.npz' in m['files']
    # a whole Pong game ends within ~1000 random steps, so a periodic checkpoint was taken at a game boundary
    latest = load_manifest(os.path.join(run, 'checkpoints', 'latest'))
    assert 500 <= latest['env_steps'] < 1500
    episodes = open(os.path.join(run, 'episodes.csv')).read().splitlines()
    assert episodes[0].startswith('step,return,length') and len(episodes) >= 2
    score = float(episodes[1].split(',')[1])
    assert -21 <= score <= 21 and score == int(score)  # unclipped game score, whole game (21 points)


def test_pong_resumes_from_checkpoint(pong_run, tmp_path):
    run, _ = pong_run
    first = load_manifest(os.path.join(run, 'final'))
    r = _detctl('train', '--algo', 'dddqn', '--resume', os.path.join(run, 'final'), '--run-dir', str(tmp_path / 'r'),
                '--total-steps', '1800', *COMMON)
    assert 'resumed' in r.stdout and 'replay 1500)' in r.stdout  # all 1500 stored transitions restored
    m = load_manifest(os.path.join(tmp_path, 'r', 'final'))
    assert m['env_steps'] == 1800 and m['updates'] == first['updates'] + 300 // 4
    assert m['config']['buffer_size'] == 20000 and m['config']['double']
    # training went on from the saved weights: the target net of the first run is not the one of the second
    a, _ = load_checkpoint(os.path.join(run, 'final'))
    b, _ = load_checkpoint(os.path.join(tmp_path, 'r', 'final'))
    assert not all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a if k.startswith('q.'))


def test_pong_evaluates_with_same_preprocessing_and_video(pong_run, tmp_path):
    run, _ = pong_run
    final = os.path.join(run, 'final')
    m = load_manifest(final)
    env = dqn.make_eval_env(m)
    obs, _ = env.reset(seed=0)
    assert obs.shape == tuple(m['observation_spec']['shape']) and obs.dtype == np.uint8
    names = []
    e = env
    while hasattr(e, 'env'):
        names.append(type(e).__name__)
        e = e.env
    assert 'AtariPreprocessing' in names and 'FrameStackObservation' in names
    assert 'EpisodicLife' not in names and 'ClipReward' not in names  # training-only wrappers are gone
    gif = str(tmp_path / 'pong.gif')
    r = _detctl('eval', final, '--episodes', '1', '--max-steps', '200', '--json', '--video', gif)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out['env_id'] == 'PongNoFrameskip-v4' and out['lengths'] == [200]
    assert os.path.getsize(gif) > 1000


def test_videopinball_ram_trains_and_evaluates(tmp_path):
    run = str(tmp_path / 'vp')
    _detctl('train', '--algo', 'ddqn', '--env', 'VideoPinballNoFrameskip-v4', '--run-dir', run, '--total-steps', '1200',
            '--set', 'learning_starts=300', '--set', 'buffer_size=5000', *COMMON)
    m = load_manifest(os.path.join(run, 'final'))
    assert m['preprocessing']['kind'] == 'atari-ram' and m['networks']['q']['body'] == 'mlp'
    assert m['networks']['q']['hidden'] == [512, 256, 256] and m['observation_spec']['shape'] == [128]
    r = _detctl('eval', os.path.join(run, 'final'), '--episodes', '1', '--max-steps', '100', '--json')
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out['lengths'] == [100] and out['epsilon'] == 0.05  # the checkpoint's eval_epsilon
    r = _detctl('eval', os.path.join(run, 'final'), '--episodes', '1', '--max-steps', '100', '--json',
                '--epsilon', '0')
    assert json.loads(r.stdout.strip().splitlines()[-1])['epsilon'] == 0.0
    bad = subprocess.run([os.path.join(BIN, 'detctl'), 'eval', os.path.join(run, 'final'), '--epsilon', '1.5'],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and '--epsilon must be in [0, 1]' in bad.stderr, bad.stderr[-2000:]
    td3 = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'results', 'actors', 'Hopper-v5')
    bad = subprocess.run([os.path.join(BIN, 'detctl'), 'eval', td3, '--epsilon', '0.1'],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and 'td3 acts deterministically' in bad.stderr, bad.stderr[-2000:]


def test_a3c_runs_on_pong_pixels(tmp_path):
    run = str(tmp_path / 'a3c')
    _detctl('train', '--algo', 'a3c', '--env', 'PongNoFrameskip-v4', '--run-dir', run, '--total-steps', '600',
            '--set', 'workers=2', *COMMON)
    m = load_manifest(os.path.join(run, 'final'))
    assert m['algo'] == 'a3c' and m['networks']['actor_critic']['body'] == 'cnn' and m['env_steps'] >= 600
    assert m['preprocessing']['kind'] == 'atari-pixels'
    r = _detctl('eval', os.path.join(run, 'final'), '--episodes', '1', '--max-steps', '50', '--json')
    assert json.loads(r.stdout.strip().splitlines()[-1])['lengths'] == [50]
    bad = subprocess.run([os.path.join(BIN, 'detctl'), 'eval', os.path.join(run, 'final'), '--epsilon', '0.1'],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and 'is for the DQN family' in bad.stderr, bad.stderr[-2000:]


@pytest.mark.parametrize('algo, env_id, bad, message', [
    ('dqn', 'PongNoFrameskip-v4', 'obs_type=rgb', "obs_type must be one of pixels | ram, got 'rgb'"),
    ('a3c', 'CartPole-v1', 'optimizer=sgd', "optimizer must be one of rmsprop | adam, got 'sgd'"),
])
def test_bad_config_is_a_clear_error_not_a_traceback(algo, env_id, bad, message, tmp_path):
    r = subprocess.run([os.path.join(BIN, 'detctl'), 'train', '--algo', algo, '--env', env_id, '--set', bad,
                        '--run-dir', str(tmp_path / 'x'), '--no-progress'], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and message in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
