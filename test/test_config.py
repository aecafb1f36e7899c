"""Config resolution order, packaged profiles (seed Table 2, TD3 paper) and clear errors."""
import pytest

from policies.config import ConfigError, load_config


def test_defaults_then_env_then_profile_then_set():
    cfg = load_config('td3', 'Ant-v5', sets=['batch_size=64', 'hidden=[64, 64]', 'actor_lr=1e-3'])
    assert cfg['twin_critics'] and cfg['target_smoothing'] and cfg['policy_delay'] == 2 and cfg['tau'] == 0.005
    assert cfg['env_kwargs'] == {'include_cfrc_ext_in_observation': False}      # per-env file
    assert cfg['batch_size'] == 64 and cfg['hidden'] == [64, 64] and cfg['actor_lr'] == 1e-3


def test_seed_profiles_carry_the_report_settings():
    hop = load_config('ddpg', 'Hopper-v5', 'seed')
    assert (hop['target_sync'], hop['hard_sync_every'], hop['batch_size'], hop['buffer_size']) == \
        ('hard', 50, 64, 100000)
    assert not hop['twin_critics'] and hop['policy_delay'] == 1
    hc = load_config('ddpg', 'HalfCheetah-v5', 'seed')
    assert hc['critic_weight_decay'] == 0.005 and hc['smoothing_noise'] == 0.01 and hc['policy_delay'] == 2
    assert load_config('td3', 'HalfCheetah-v5', 'paper')['batch_size'] == 100


def test_errors_are_clear(tmp_path):
    with pytest.raises(ConfigError, match='unknown config key'):
        load_config('td3', 'Hopper-v5', sets=['batchsize=3'])
    with pytest.raises(ConfigError, match='key=value'):
        load_config('td3', 'Hopper-v5', sets=['batch_size'])
    with pytest.raises(ConfigError, match='neither a file nor a packaged profile'):
        load_config('td3', 'Hopper-v5', 'nosuchprofile')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('[1, 2')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_config('td3', 'Hopper-v5', str(bad))
    with pytest.raises(ConfigError, match='unknown algorithm'):
        load_config('sac', 'Hopper-v5')
