"""results/wallclock.py: a run's training seconds from its CSV logs, over old- and new-style resumes;
results/time_to_score.py: the first evaluation at a score and the seconds to it; results/env_steps.py: a
checkpoint's env steps; results/train.sh: which checkpoint a rerun resumes from; results/snapshot.sh: keeping a
checkpoint's weights; results/robust_pick.py: ranking candidate robust actors by their matrices."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'results'))
import robust_pick  # noqa: E402 - importable once sys.path names results/
import time_to_score  # noqa: E402 - importable once sys.path names results/
import wallclock  # noqa: E402 - importable once sys.path names results/


def _rows(*pairs):
    return [{'step': str(s), 'wall_s': str(w)} for s, w in pairs]


def test_old_style_restarts_are_summed_and_new_style_resumes_continue_one_series():
    # old style: the second process restarts wall_s at 0 and repeats steps 240-260 (interrupted at 260,
    # resumed from 240); then a new-style resume from 400 continues the series (rows past it dropped)
    rows = _rows((100, 50), (200, 100), (260, 130), (250, 5), (300, 30), (400, 80), (450, 105), (500, 130))
    assert wallclock.processes(rows) == [(100, 260, 130.0), (250, 500, 130.0)]
    assert wallclock.seconds_to(rows, 300) == 130 + 30
    assert wallclock.seconds_to(rows, 200) == 100
    assert wallclock.seconds_to(rows, 501) is None


def test_rows_without_a_step_or_wall_are_skipped(tmp_path):
    (tmp_path / 'episodes.csv').write_text('step,return,length,wall_s\n10,1.0,10,1.5\n,,,\n20,2.0,10,3.0\n')
    rows = wallclock.read_rows(str(tmp_path))
    assert wallclock.processes(rows) == [(10.0, 20.0, 3.0)]


def test_time_to_score_takes_the_first_evaluation_at_the_score_and_its_seconds(tmp_path, capsys):
    (tmp_path / 'evals.csv').write_text('step,mean,std,episodes,wall_s\n100,5.0,0,10,1\n200,9.5,0,10,2\n'
                                        '300,8.0,0,10,3\n400,12.0,0,10,4\n')
    # a resume from 250 restarted the clock (old style): 120 s to step 260, then 30 s more to step 400
    (tmp_path / 'episodes.csv').write_text('step,return,length,wall_s\n100,1,10,40\n200,1,10,80\n260,1,10,120\n'
                                           '250,1,10,5\n400,1,10,30\n')
    assert time_to_score.first_reaching(str(tmp_path), 9) == ((200.0, 9.5), (400.0, 12.0))
    assert time_to_score.first_reaching(str(tmp_path), 13) == (None, (400.0, 12.0))
    sys.argv = ['time_to_score.py', '%s:9,12,13' % tmp_path]
    time_to_score.main()
    table = capsys.readouterr().out.splitlines()
    assert table[2].endswith('| 9 | 10 | 0k | 0.02 h |') and '| 12 | 12 | 0k | 0.04 h |' in table[3], table
    assert 'not reached (best 12 at 0k)' in table[4], table


def _train_sh(tmp_path, checkpoints):
    """Runs a copy of results/train.sh in tmp_path with a .venv/bin/detctl that prints its arguments, after
    writing the given {checkpoint dir (relative to the run): env step} checkpoints."""
    import shutil
    import subprocess
    (tmp_path / 'results').mkdir()
    for name in ('train.sh', 'env_steps.py'):
        shutil.copy(os.path.join(ROOT, 'results', name), tmp_path / 'results' / name)
    fake = tmp_path / '.venv' / 'bin' / 'detctl'
    fake.parent.mkdir(parents=True)
    fake.write_text('#!/bin/sh\necho "$@"\n')
    fake.chmod(0o755)
    (fake.parent / 'python').symlink_to(sys.executable)  # train.sh reads the manifests with the venv's python
    run = tmp_path / 'runs' / 'results' / 'Hopper-v5' / 'td3-s0'
    for d, step in checkpoints.items():
        (run / d).mkdir(parents=True)
        (run / d / 'manifest.json').write_text('{"format": 1, "env_steps": %d, "resumable": true, "eval": {"step": 5}}'
                                               % step)
    out = subprocess.run(['bash', str(tmp_path / 'results' / 'train.sh'), 'td3', 'Hopper-v5', '0',
                          '--set', 'total_steps=2000000'], capture_output=True, text=True, check=True).stdout
    return out.split()


def test_train_sh_resumes_from_the_newer_of_latest_and_final(tmp_path):
    args = _train_sh(tmp_path, {'checkpoints/latest': 990000, 'final': 1000000})
    assert args[args.index('--resume') + 1] == 'runs/results/Hopper-v5/td3-s0/final'
    assert 'total_steps=2000000' in args and '--env' not in args


def test_train_sh_prefers_latest_when_it_is_newer_or_final_is_absent(tmp_path):
    args = _train_sh(tmp_path, {'checkpoints/latest': 1200000, 'final': 1000000})
    assert args[args.index('--resume') + 1] == 'runs/results/Hopper-v5/td3-s0/checkpoints/latest'
    (tmp_path / 'again').mkdir()
    args = _train_sh(tmp_path / 'again', {'checkpoints/latest': 50000})
    assert args[args.index('--resume') + 1] == 'runs/results/Hopper-v5/td3-s0/checkpoints/latest'


def test_train_sh_starts_fresh_without_checkpoints(tmp_path):
    args = _train_sh(tmp_path, {})
    assert '--resume' not in args and args[args.index('--env') + 1] == 'Hopper-v5'


def test_env_steps_reads_a_manifest_and_refuses_a_missing_or_bad_one(tmp_path, capsys):
    import env_steps
    for name, text in (('good', '{"env_steps": 1200, "resumable": true}'), ('actor', '{"env_steps": 1500}'),
                       ('bad', '{"env_steps": "many"'), ('nosteps', '{"resumable": true}')):
        (tmp_path / name).mkdir()
        (tmp_path / name / 'manifest.json').write_text(text)
    assert env_steps.main([str(tmp_path / 'good')]) == 0 and capsys.readouterr().out == '1200\n'
    for name in ('bad', 'nosteps', 'absent'):
        assert env_steps.main([str(tmp_path / name)]) == 1
        assert 'no manifest.json with env_steps' in capsys.readouterr().err
    # the newest resumable: 'actor' has more steps but cannot be resumed
    assert env_steps.main(['--newest-resumable'] + [str(tmp_path / n) for n in ('bad', 'actor', 'good')]) == 0
    assert capsys.readouterr().out == str(tmp_path / 'good') + '\n'
    assert env_steps.main(['--newest-resumable', str(tmp_path / 'absent')]) == 0 and capsys.readouterr().out == ''


def _snapshot_sh(tmp_path, weights, claimed_sha256):
    """Runs a copy of results/snapshot.sh on a run whose checkpoints/latest holds `weights` and a manifest
    claiming `claimed_sha256` for them."""
    import shutil
    import subprocess
    (tmp_path / 'results').mkdir()
    for name in ('snapshot.sh', 'env_steps.py'):
        shutil.copy(os.path.join(ROOT, 'results', name), tmp_path / 'results' / name)
    (tmp_path / '.venv' / 'bin').mkdir(parents=True)
    (tmp_path / '.venv' / 'bin' / 'python').symlink_to(sys.executable)
    latest = tmp_path / 'run' / 'checkpoints' / 'latest'
    latest.mkdir(parents=True)
    (latest / 'weights.safetensors').write_bytes(weights)
    (latest / 'replay.npz').write_bytes(b'not copied')
    (latest / 'manifest.json').write_text('{"env_steps": 4242, "weights_sha256": "%s"}' % claimed_sha256)
    return subprocess.run(['bash', str(tmp_path / 'results' / 'snapshot.sh'), 'run'], cwd=tmp_path,
                          capture_output=True, text=True)


def test_snapshot_sh_copies_weights_and_manifest_only(tmp_path):
    import hashlib
    out = _snapshot_sh(tmp_path, b'weights', hashlib.sha256(b'weights').hexdigest())
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'run/stopped-4242'
    assert sorted(os.listdir(tmp_path / 'run' / 'stopped-4242')) == ['manifest.json', 'weights.safetensors']


def test_snapshot_sh_refuses_weights_that_do_not_match_their_manifest(tmp_path):
    out = _snapshot_sh(tmp_path, b'weights', '0' * 64)   # as if latest was replaced between the two copies
    assert out.returncode != 0 and 'changed while copying' in out.stderr
    assert sorted(os.listdir(tmp_path / 'run')) == ['checkpoints']   # no partial copy left behind


def test_plot_legend_says_how_each_run_evaluates(tmp_path):
    # DQN evaluates epsilon-greedy (eval_epsilon), the others deterministically: the curves' legend must not
    # call an epsilon 0.05 evaluation deterministic.
    from policies.plot import _eval_label
    dqn, td3, broken = tmp_path / 'dqn', tmp_path / 'td3', tmp_path / 'broken'
    for d, text in ((dqn, 'algo: dddqn\neval_epsilon: 0.05\n'), (td3, 'algo: td3\n'), (broken, ': [\n')):
        d.mkdir()
        (d / 'config.yaml').write_text(text)
    assert _eval_label(str(dqn)) == 'eval, epsilon 0.05'
    assert _eval_label(str(td3)) == 'eval, deterministic'
    assert _eval_label(str(broken)) == 'eval'
    assert _eval_label(str(tmp_path / 'missing')) == 'eval'


def test_plot_and_compare_refuse_bad_run_directories_with_one_line(tmp_path, capsys):
    # A wrong path or a corrupt config.yaml is the user's input: exit 2 with the file named, no traceback.
    from detctl_ros import cli
    good = tmp_path / 'good'
    good.mkdir()
    (good / 'config.yaml').write_text('algo: td3\nenv_id: Hopper-v5\ntotal_steps: 100\n')
    (good / 'episodes.csv').write_text('step,return,length,wall_s\n50,1.0,50,1.0\n100,2.0,50,2.0\n')
    corrupt = tmp_path / 'corrupt'
    corrupt.mkdir()
    (corrupt / 'config.yaml').write_text('algo: [td3\n')
    (corrupt / 'episodes.csv').write_text((good / 'episodes.csv').read_text())
    missing = str(tmp_path / 'missing')
    png = str(tmp_path / 'out.png')
    cases = [(['compare', str(good), str(corrupt), '--out', png], 'is not valid YAML'),
             (['compare', str(good), missing, '--out', png], 'is missing'),
             (['plot', str(good), missing, '--out', png], 'has no episodes.csv')]
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.startswith('detctl %s: error:' % argv[0]), (argv, err)
    assert not os.path.exists(png)
    assert cli.main(['compare', str(good), str(good), '--out', png]) == 0   # the good one still compares
    assert os.path.exists(png)


def _matrix(tmp_path, name, nominal, delay2, mass):
    from policies.robustness import row, write_csv
    rows = [row('nominal', [nominal]), row('action delay 2', [delay2], nominal), row('mass x0.8', [mass], nominal)]
    return write_csv(rows, str(tmp_path / ('%s.csv' % name)))


def test_robust_pick_ranks_by_the_worst_requirement_and_says_which_are_shippable(tmp_path, capsys):
    standing = _matrix(tmp_path, 'standing', 300.0, 300.0, 300.0)      # holds every row, far below the nominal bar
    fragile = _matrix(tmp_path, 'fragile', 3600.0, 360.0, 3500.0)      # delay 2 at 10 %
    robust = _matrix(tmp_path, 'robust', 3500.0, 3150.0, 2975.0)       # 90 % and 85 %, nominal 3500 / 3400: shippable
    hold = ['--hold', 'action delay 2', 'mass x0.8', '--min-nominal', '3400']
    assert robust_pick.main([standing, fragile, robust] + hold) == 0
    table = capsys.readouterr().out.splitlines()
    assert [line.split(' | ')[0] for line in table[2:]] == ['| robust', '| fragile', '| standing'], table
    assert table[2].endswith('| 90 % | 85 % | 1.03 | yes |') and table[3].endswith('| no |'), table
    assert robust_pick.main([standing, fragile] + hold) == 1   # none shippable: exit status 1
    capsys.readouterr()
    with pytest.raises(SystemExit, match='no row friction x1.3'):   # a missing row is refused
        robust_pick.main([robust, '--hold', 'friction x1.3'])
    with pytest.raises(SystemExit, match='no such matrix: .*absent.csv'):   # e.g. a glob that matched nothing
        robust_pick.main([robust, str(tmp_path / 'absent.csv'), '--hold', 'mass x0.8'])
