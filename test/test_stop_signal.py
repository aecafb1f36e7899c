"""`detctl train` stopped by SIGTERM or Ctrl-C (SIGINT) writes a resumable checkpoint at the next episode end
and exits 128 + signal; every episode it logged is inside that checkpoint, and `--resume` finishes the run."""
import os
import signal
import subprocess
import sys
import time

import pytest

from policies.checkpoint import load_manifest
from policies.logger import read_csv

BIN = os.path.dirname(sys.executable)
NEVER = 'checkpoint_every=100000000'   # no periodic checkpoint: the one found was written on the signal
RUNS = {
    'td3': ('InvertedPendulum-v5', signal.SIGTERM, ['hidden=[32,32]', 'learning_starts=300', 'batch_size=32',
                                                    'eval_every=100000000', 'threads=1']),
    'dqn': ('CartPole-v1', signal.SIGINT, ['learning_starts=200', 'batch_size=16', 'eval_every=0',
                                           'eval_episodes=0', 'stop_return=null']),
    'a3c': ('CartPole-v1', signal.SIGTERM, ['workers=1', 'eval_every=0', 'eval_episodes=1', 'stop_return=null']),
}


def _interactive_sigint():
    # A job started in the background (`nohup ... &`, some CI runners) inherits SIGINT ignored, and
    # `detctl train` rightly keeps an ignored SIGINT ignored; the child gets a terminal's default instead.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _sets(items):
    return [a for s in items for a in ('--set', s)]


@pytest.mark.parametrize('algo', sorted(RUNS))
def test_signal_stops_at_an_episode_end_with_a_resumable_checkpoint(tmp_path, algo):
    env, sig, sets = RUNS[algo]
    run = str(tmp_path / 'run')
    common = ['--no-progress'] + _sets(sets + [NEVER, 'tensorboard=false'])
    proc = subprocess.Popen([os.path.join(BIN, 'detctl'), 'train', '--algo', algo, '--env', env, '--run-dir', run,
                             '--set', 'total_steps=10000000'] + common,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_interactive_sigint)
    episodes = os.path.join(run, 'episodes.csv')
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(episodes) and len(read_csv(episodes)) >= 20:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    logged = int(read_csv(episodes)[-1]['step'])
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, (proc.returncode, err[-2000:])
    assert 'stopping at the next episode end' in err and out.strip().endswith(os.path.join('checkpoints', 'latest'))
    latest = os.path.join(run, 'checkpoints', 'latest')
    m = load_manifest(latest)
    assert m['resumable'] and m['env_steps'] >= logged, (m['env_steps'], logged)
    assert not os.path.exists(os.path.join(run, 'final'))
    r = subprocess.run([os.path.join(BIN, 'detctl'), 'train', '--algo', algo, '--resume', latest,
                        '--set', 'total_steps=%d' % (m['env_steps'] + 500)] + common,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert load_manifest(os.path.join(run, 'final'))['env_steps'] >= m['env_steps'] + 500


def test_a_stop_request_ends_with_its_block():
    from policies import stop_signal
    before = signal.getsignal(signal.SIGTERM)
    with stop_signal.stop_at_episode_end_on_signals() as stopped_by:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)   # the handler runs between bytecodes of this thread
        assert stop_signal.requested() == signal.SIGTERM
    assert stopped_by == [signal.SIGTERM] and stop_signal.requested() is None
    assert signal.getsignal(signal.SIGTERM) is before
