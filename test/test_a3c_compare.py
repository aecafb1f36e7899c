"""`detctl compare`: TD3 (deterministic) vs A3C (Gaussian, stochastic) trained on the same MuJoCo task and
budget from the CLI, then a table and one overlaid plot. Tiny budget: checks the plumbing, not who wins."""
import os
import subprocess
import sys

BIN = os.path.dirname(sys.executable)


def _detctl(*args, timeout=600):
    return subprocess.run([os.path.join(BIN, 'detctl'), *args], capture_output=True, text=True, timeout=timeout)


def test_compare_trains_td3_and_a3c_on_one_budget_and_plots(tmp_path):
    out_dir, png, md = str(tmp_path / 'cmp'), str(tmp_path / 'cmp.png'), str(tmp_path / 'cmp.md')
    r = _detctl('compare', '--env', 'InvertedPendulum-v5', '--algos', 'td3,a3c', '--total-steps', '3000',
                '--out-dir', out_dir, '--out', png, '--table', md, '--set', 'eval_every=1500',
                '--set', 'eval_episodes=2', '--set', 'td3:learning_starts=500', '--set', 'a3c:workers=2',
                '--set', 'tensorboard=false')
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    table = open(md).read()
    rows = [ln for ln in table.splitlines() if ln.startswith('| td3') or ln.startswith('| a3c')]
    assert len(rows) == 2 and 'deterministic' in rows[0] and 'stochastic' in rows[1], table
    assert all('InvertedPendulum-v5 | 3000 |' in ln for ln in rows), table
    assert open(png, 'rb').read(8) == b'\x89PNG\r\n\x1a\n'
    for algo in ('td3', 'a3c'):
        assert os.path.exists(os.path.join(out_dir, algo, 'final', 'manifest.json'))
    # A3C's checkpoint serves a deterministic policy through the same eval path as TD3 (action_spec, ctrl).
    r = _detctl('eval', os.path.join(out_dir, 'a3c', 'final'), '--episodes', '1', '--json')
    assert r.returncode == 0, r.stderr[-2000:]

    # Runs with different budgets are refused unless asked for.
    r = _detctl('compare', os.path.join(out_dir, 'td3'), os.path.join(out_dir, 'a3c'), '--out', png)
    assert r.returncode == 0
    other = str(tmp_path / 'a3c-short')
    r = _detctl('train', '--algo', 'a3c', '--env', 'InvertedPendulum-v5', '--total-steps', '500', '--run-dir', other,
                '--no-progress', '--set', 'eval_episodes=1', '--set', 'tensorboard=false', '--set', 'eval_every=0')
    assert r.returncode == 0, r.stderr[-2000:]
    r = _detctl('compare', os.path.join(out_dir, 'td3'), other, '--out', png)
    assert r.returncode != 0 and 'same' in (r.stderr + r.stdout)
