"""Robustness matrix: the nominal row is `detctl eval`'s return, perturbed rows differ, outputs and CLI errors;
and the realtime row over real topics (sim_bridge + policy_node processes)."""
import os

import pytest

from detctl_ros.cli import main as detctl
from policies import robustness
from policies.actor import load_actor
from policies.envs import make_env
from policies.evaluate import evaluate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HOPPER = os.path.join(ROOT, 'results', 'actors', 'Hopper-v5')


def test_nominal_row_is_detctl_evals_return_and_perturbations_change_it():
    policy = load_actor(HOPPER)
    want = evaluate(policy, make_env('Hopper-v5'), 1, seed=2)
    rows = [robustness.PERTURBATIONS[0], ('action delay 2', {'action_delay': 2}), ('noise', {'obs_noise': 0.05}),
            ('heavy', {'mass_scale': 1.2})]
    result = robustness.evaluate_matrix(policy, lambda: make_env('Hopper-v5'), 1, seed=2, perturbations=rows)
    nominal = result['rows'][0]
    assert nominal['returns'] == want and nominal['pct_of_nominal'] == 100.0
    assert len(result['obs_std']) == 11 and min(result['obs_std']) > 0
    for r in result['rows'][1:]:
        assert r['returns'] != want
        assert r['pct_of_nominal'] == pytest.approx(100 * r['mean'] / nominal['mean'])
    # the same seed gives the same perturbed returns again (noise from the env's seeded RNG)
    again = robustness.evaluate_matrix(policy, lambda: make_env('Hopper-v5'), 1, seed=2, perturbations=rows)
    assert [r['returns'] for r in again['rows']] == [r['returns'] for r in result['rows']]


def test_first_row_must_be_nominal():
    with pytest.raises(ValueError, match='nominal'):
        robustness.evaluate_matrix(None, None, perturbations=(('delay', {'action_delay': 1}),))


def test_cli_writes_table_csv_and_plot(tmp_path, capsys):
    assert detctl(['robustness', HOPPER, '--episodes', '1', '--out', str(tmp_path), '--name', 'hop']) == 0
    out = capsys.readouterr().out
    names = [name for name, _ in robustness.PERTURBATIONS]
    for name in names:
        assert name in out
    rows = robustness.read_csv(str(tmp_path / 'hop.csv'))
    assert [r['perturbation'] for r in rows] == names
    assert rows[0]['pct_of_nominal'] == 100.0 and all(len(r['returns']) == 1 for r in rows)
    assert (tmp_path / 'hop.png').stat().st_size > 10_000
    assert '| action delay 1 |' in (tmp_path / 'hop.md').read_text()


@pytest.mark.parametrize('argv,words', [
    (['/no/such/checkpoint'], '/no/such/checkpoint'),
    ([HOPPER, '--episodes', '0'], '--episodes'),
    ([HOPPER, '--busy-cores', 'two'], '--busy-cores'),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, words):
    assert detctl(['robustness', *argv, '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('detctl robustness: error:') and words in err and '\n' not in err
    assert not os.listdir(tmp_path)


def test_realtime_row_over_topics_is_driven_by_the_policy_from_the_first_step():
    """A realtime bridge started before the policy answers counts episodes that fall over under zero effort
    (Hopper: 131 over 141 steps); started paused and resumed once matched, the policy drives it from its first
    step. Paced at 50 ms per step instead of Hopper's 8 ms and cut at 200 steps, so that a loaded test
    machine's late commands (a delay: see the delay rows) do not decide it; the full-rate rows are
    `detctl robustness --realtime`'s."""
    from detctl_ros.robustness import realtime_episodes
    want = evaluate(load_actor(HOPPER), make_env('Hopper-v5'), 1, seed=0, max_steps=200)[0]   # 581
    eps, counters = realtime_episodes(HOPPER, 'Hopper-v5', {}, 1, 0, busy_cores=0, timeout=120,
                                      bridge_params={'control_period': 0.05, 'max_episode_steps': 200})
    assert int(counters['steps']) >= 200 and int(counters['commands_received']) >= 190, counters
    assert len(eps) == 1 and eps[0]['seed'] == 0 and eps[0]['episode'] == 0
    assert eps[0]['length'] == 200 and eps[0]['truncated'], eps
    assert eps[0]['return'] > 0.8 * want, (eps, want)
    assert eps[0]['wall_s'] == pytest.approx(200 * 0.05, rel=0.3)  # paced by the wall clock


def test_cli_refuses_a_discrete_action_checkpoint(tmp_path, capsys):
    from policies import dqn
    from policies.config import load_config
    cfg = load_config('dqn', 'CartPole-v1', None, ['total_steps=300', 'learning_starts=100', 'eval_every=1000000',
                                                   'hidden=[16,16]', 'save_replay=false'])
    cfg.update(run_dir=str(tmp_path / 'run'), resume=None, command='pytest', progress=False)
    final = dqn.train(cfg)
    capsys.readouterr()
    assert detctl(['robustness', final, '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert 'discrete actions' in err and '\n' not in err
    assert not (tmp_path / 'out').exists()


def test_cli_realtime_row_is_written_with_its_note(tmp_path, capsys):
    assert detctl(['robustness', HOPPER, '--episodes', '1', '--realtime', '--busy-cores', '1',
                   '--out', str(tmp_path)]) == 0
    rows = robustness.read_csv(str(tmp_path / 'Hopper-v5.csv'))
    assert [r['perturbation'] for r in rows][-1] == 'realtime, 1 busy cores'
    note = rows[-1]['note']
    assert 'realtime factor' in note and 'load average' in note and 'commands_received' in note, note
    assert len(rows[-1]['returns']) == 1
