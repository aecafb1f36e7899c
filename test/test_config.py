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


def test_typed_configs_write_each_default_once_and_check_sets():
    import dataclasses
    import os
    from policies.config import CONFIG_ROOT, config_schema, defaults, read_yaml
    for algo in ('td3', 'td7', 'dqn', 'a3c'):
        schema = config_schema(algo)
        assert all(f.metadata.get('doc') for f in dataclasses.fields(schema)), algo
        # the folder's default.yaml restates none of the dataclass's defaults
        base = read_yaml(os.path.join(CONFIG_ROOT, algo, 'default.yaml'))
        assert all(base[k] != v for k, v in defaults(schema).items() if k in base), (algo, base)
    ddpg_base = read_yaml(os.path.join(CONFIG_ROOT, 'ddpg', 'default.yaml'))
    assert ddpg_base and all(ddpg_base[k] != v for k, v in defaults(config_schema('ddpg')).items() if k in ddpg_base)
    assert load_config('td3', 'Hopper-v5', sets=['fast_path=off'])['fast_path'] == 'off'   # YAML's bare off
    assert load_config('td3', 'Hopper-v5', sets=['total_steps=2e5'])['total_steps'] == 200000
    with pytest.raises(ConfigError, match='target_sync must be one of soft | hard'):
        load_config('td3', 'Hopper-v5', sets=['target_sync=sideways'])
    with pytest.raises(ConfigError, match='twin_critics must be bool'):
        load_config('td3', 'Hopper-v5', sets=['twin_critics=3'])
    with pytest.raises(ConfigError, match='hidden must be list'):
        load_config('ddpg', 'Hopper-v5', sets=['hidden=64'])
    assert load_config('dqn', 'PongNoFrameskip-v4', 'seed')['max_grad_norm'] is None      # Optional
    assert load_config('dqn', 'PongNoFrameskip-v4', sets=['amp_bf16=auto'])['amp_bf16'] == 'auto'   # bool or str
    with pytest.raises(ConfigError, match='loss must be one of huber | mse'):
        load_config('dddqn', 'PongNoFrameskip-v4', sets=['loss=l1'])
    with pytest.raises(ConfigError, match='obs_type must be one of pixels | ram'):
        load_config('a3c', 'PongNoFrameskip-v4', sets=['obs_type=rgb'])


def test_detctl_config_lists_every_key_with_its_type_and_doc(capsys):
    from detctl_ros.cli import main
    assert main(['config', 'td7', '--env', 'Hopper-v5', '--set', 'lap=false']) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith('lap '))
    assert 'false' in line and 'bool' in line and 'LAP' in line
