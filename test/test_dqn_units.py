"""DQN-family definitions against their formulas on hand-made tensors; epsilon schedules at given steps."""
import pytest
import torch

from policies.config import ConfigError
from policies.dqn import epsilon_at, td_target
from policies.networks import build_network
from policies.networks_discrete import dueling_combine


def test_dqn_target_takes_max_of_target_net():
    rew = torch.tensor([1.0, 0.5, -1.0])
    done = torch.tensor([0.0, 1.0, 0.0])
    q_next_target = torch.tensor([[1.0, 3.0, 2.0], [9.0, 9.0, 9.0], [-1.0, -2.0, -0.5]])
    y = td_target(rew, done, 0.9, q_next_target)
    assert torch.allclose(y, torch.tensor([1.0 + 0.9 * 3.0, 0.5, -1.0 + 0.9 * -0.5]))


def test_double_target_argmax_online_value_target():
    # seed eq. 3: y = r + gamma * Qhat(s', argmax_a' Q(s', a'))
    rew = torch.tensor([0.0, 1.0])
    done = torch.tensor([0.0, 0.0])
    q_next_online = torch.tensor([[5.0, 1.0, 0.0], [0.0, 0.1, 0.2]])   # online argmax: 0, 2
    q_next_target = torch.tensor([[2.0, 7.0, 3.0], [4.0, 8.0, -1.0]])  # target max would be 7, 8
    y = td_target(rew, done, 0.5, q_next_target, q_next_online)
    assert torch.allclose(y, torch.tensor([0.0 + 0.5 * 2.0, 1.0 + 0.5 * -1.0]))
    assert not torch.allclose(y, td_target(rew, done, 0.5, q_next_target))


def test_n_step_target_takes_a_discount_per_sample():
    # rew already holds r_t + gamma r_(t+1) + ...; the bootstrap is discounted by gamma^m, m per sample
    rew = torch.tensor([2.71, 1.0, 0.5])
    done = torch.tensor([0.0, 0.0, 1.0])
    discount = torch.tensor([0.729, 0.9, 0.81])
    q_next_target = torch.tensor([[1.0, 2.0], [3.0, -1.0], [5.0, 5.0]])
    y = td_target(rew, done, discount, q_next_target)
    assert torch.allclose(y, torch.tensor([2.71 + 0.729 * 2.0, 1.0 + 0.9 * 3.0, 0.5]))


def test_n_step_is_refused_where_no_replay_implements_it(tmp_path):
    from policies.config import ConfigError, load_config
    from policies.dqn import train
    cfg = load_config('dqn', 'CartPole-v1', None, ['n_step=3'])
    cfg.update(run_dir=str(tmp_path), resume=None, command='test', progress=False)
    with pytest.raises(ConfigError, match='frame replay only'):
        train(cfg)
    cfg['n_step'] = 0
    with pytest.raises(ConfigError, match='integer >= 1'):
        train(cfg)


def test_dueling_combine_formula():
    v = torch.tensor([[1.0], [-2.0]])
    a = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 6.0]])
    q = dueling_combine(v, a)
    assert torch.allclose(q, torch.tensor([[0.0, 1.0, 2.0], [-4.0, -4.0, 2.0]]))
    assert torch.allclose(q.mean(1, keepdim=True), v)  # mean-subtracted advantages: mean Q = V


def test_dueling_network_equals_streams():
    torch.manual_seed(0)
    net = build_network({'type': 'q_network', 'body': 'mlp', 'in_dim': 4, 'hidden': [8], 'n_actions': 3,
                         'dueling': True, 'head_hidden': 0})
    x = torch.randn(5, 4)
    z = net.body(x)
    v, adv = net.value(z), net.advantage(z)
    assert torch.allclose(net(x), v + adv - adv.mean(1, keepdim=True))


@pytest.mark.parametrize('dueling', [False, True], ids=['plain', 'dueling'])
@pytest.mark.parametrize('body', [{'head_hidden': 0},
                                  {'head_hidden': 16, 'activation': 'tanh', 'input_scale': 1 / 255}],
                         ids=['relu', 'tanh-scaled-head'])
def test_numpy_greedy_forward_equals_the_network_and_follows_its_updates(dueling, body):
    import numpy as np
    from policies.dqn import QPolicy, q_numpy_plan, q_numpy_values
    torch.manual_seed(0)
    net = build_network({'type': 'q_network', 'body': 'mlp', 'in_dim': 6, 'hidden': [32, 24], 'n_actions': 4,
                         'dueling': dueling, **body})
    x = torch.randn(64, 6) * 40
    policy = QPolicy(net, 4)
    for _ in range(2):   # before and after an optimiser step, made in place on the parameters the plan views
        want = net(x).detach().numpy()
        got = np.stack([q_numpy_values(policy.plan, row) for row in x.numpy()])
        assert np.allclose(got, want, rtol=1e-5, atol=1e-5)
        assert [int(policy.act(row)) for row in x.numpy()] == list(want.argmax(1))
        opt = torch.optim.Adam(net.parameters(), lr=0.1)
        net(x).pow(2).mean().backward()
        opt.step()
    cnn = build_network({'type': 'q_network', 'body': 'cnn', 'in_channels': 4, 'size': 84, 'channels': [8, 8, 8],
                         'kernels': [8, 4, 3], 'strides': [4, 2, 1], 'n_actions': 6, 'dueling': False,
                         'head_hidden': 0})
    assert q_numpy_plan(cnn) is None and q_numpy_plan(net.to(torch.float64)) is None   # torch runs these


def test_nature_cnn_shapes_uint8_in():
    net = build_network({'type': 'q_network', 'body': 'cnn', 'in_channels': 4, 'size': 84, 'channels': [32, 64, 64],
                         'kernels': [8, 4, 3], 'strides': [4, 2, 1], 'n_actions': 6, 'dueling': False,
                         'head_hidden': 512})
    assert net.body.out_dim == 3136
    assert net(torch.zeros(2, 4, 84, 84, dtype=torch.uint8)).shape == (2, 6)


SEED = {'eps_schedule': 'episodes', 'eps_start': 0.6, 'eps_end': 0.1, 'eps_episodes': 500}
STANDARD = {'eps_schedule': 'steps', 'eps_start': 1.0, 'eps_end': 0.01, 'eps_fraction': 0.1,
            'total_steps': 10_000_000}


@pytest.mark.parametrize('games, eps', [(0, 0.6), (100, 0.5), (250, 0.35), (500, 0.1), (2000, 0.1)])
def test_seed_schedule_over_500_episodes(games, eps):
    assert epsilon_at(SEED, step=123456, games=games) == pytest.approx(eps)


@pytest.mark.parametrize('step, eps', [(0, 1.0), (500_000, 0.505), (999_999, 0.01 + 0.99 * 1e-6),
                                       (1_000_000, 0.01), (9_000_000, 0.01)])
def test_standard_schedule_over_10_percent_of_steps(step, eps):
    assert epsilon_at(STANDARD, step=step, games=7) == pytest.approx(eps)


def test_unknown_schedule_is_a_clear_error():
    with pytest.raises(ValueError, match='eps_schedule'):
        epsilon_at({'eps_schedule': 'exp'}, 0, 0)


@pytest.mark.parametrize('env_id', ['PongNoFrameskip-v4', 'BreakoutNoFrameskip-v4', 'BoxingNoFrameskip-v4',
                                    'VideoPinballNoFrameskip-v4'])
def test_packaged_profiles_standard_and_seed(env_id):
    from policies.config import load_config
    std = load_config('dqn', env_id)
    assert std['batch_size'] == 32 and std['train_every'] == 4 and std['cnn_channels'] == [32, 64, 64]
    assert epsilon_at(std, 0, 0) == 1.0 and epsilon_at(std, std['total_steps'] // 10, 0) == pytest.approx(0.01)
    seed = load_config('dddqn', env_id, 'seed')
    assert seed['double'] and seed['dueling']  # the algorithm name still sets the flags
    assert seed['lr'] == 5e-4 and seed['batch_size'] == 32 and seed['loss'] == 'mse' and seed['gamma'] == 0.99
    assert 20_000 <= seed['buffer_size'] <= 100_000 and 100 <= seed['target_update_every'] <= 500
    assert 16 <= seed['train_every'] <= 50 and 100 <= seed['max_episodes'] <= 500
    assert epsilon_at(seed, 10 ** 6, 0) == 0.6 and epsilon_at(seed, 0, 500) == pytest.approx(0.1)
    assert (std['obs_type'] == 'ram') == (seed['obs_type'] == 'ram') == env_id.startswith('VideoPinball')


def test_amp_bf16_auto_follows_the_cpu_and_bad_values_are_refused(capsys):
    from policies.cpu import cpu_has_fast_bf16
    from policies.dqn import resolve_amp_bf16
    assert resolve_amp_bf16('auto') == cpu_has_fast_bf16()
    assert resolve_amp_bf16(False) is False
    assert resolve_amp_bf16(True) is True   # an explicit choice is kept ...
    warned = 'bf16 is emulated here' in capsys.readouterr().err
    assert warned == (not cpu_has_fast_bf16())   # ... and said to be slow where it is
    with pytest.raises(ConfigError, match='amp_bf16 must be true, false or auto'):
        resolve_amp_bf16('yes')


def test_pong_fast_profile_builds_the_small_network_and_updates_every_step():
    """The `fast` Pong profile (results/pong_fast.sh): the data-efficient-Rainbow conv stack, 32x5x5/5 ->
    64x5x5/5 on 84x84 (a 3x3x64 = 576 feature map), dueling streams of 256, one update per agent step."""
    import torch
    from policies.config import load_config
    from policies.dqn import q_network_spec
    from policies.networks import build_network
    cfg = load_config('dddqn', 'PongNoFrameskip-v4', 'fast')
    assert cfg['double'] and cfg['dueling'] and cfg['train_every'] == 1 and cfg['n_step'] == 3
    q = build_network(q_network_spec(cfg, (4, 84, 84), 6, 'pixels'))
    assert q.body.out_dim == 576
    assert sum(p.numel() for p in q.parameters()) < 400_000   # vs 3.3M for the Nature dueling network
    out = q(torch.zeros(2, 4, 84, 84, dtype=torch.uint8))
    assert out.shape == (2, 6) and torch.isfinite(out).all()
