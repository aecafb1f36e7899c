"""Config resolution: packaged YAML defaults -> per-env file -> --config -> registry overrides -> --set."""
import copy
import os

import yaml

from policies.registry import ALGOS

CONFIG_ROOT = os.path.join(os.path.dirname(__file__), 'configs')


class ConfigError(ValueError):
    pass


def read_yaml(path):
    """A YAML file that must hold a mapping ({} when empty); ConfigError says what is wrong with it."""
    try:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
    except OSError as e:
        raise ConfigError('cannot read config %s: %s' % (path, e)) from e
    except yaml.YAMLError as e:
        raise ConfigError('config %s is not valid YAML: %s' % (path, e)) from e
    if not isinstance(data, dict):
        raise ConfigError('config %s must be a mapping, got %s' % (path, type(data).__name__))
    return data


def merge(base, update):
    """Recursive dict merge; `update` wins. Returns a new dict."""
    out = copy.deepcopy(base)
    for k, v in update.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_set(item):
    """'a.b=3' -> (['a', 'b'], 3). Values are YAML-parsed so numbers, bools and lists work."""
    if '=' not in item:
        raise ConfigError('--set expects key=value, got %r' % item)
    key, raw = item.split('=', 1)
    if not key:
        raise ConfigError('--set has an empty key: %r' % item)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    if isinstance(value, str):
        try:  # YAML 1.1 reads '1e-3' as a string; users mean the number
            value = float(value)
        except ValueError:
            pass
    return key.split('.'), value


def apply_sets(cfg, sets, strict=True):
    cfg = copy.deepcopy(cfg)
    for item in sets or []:
        keys, value = parse_set(item)
        node = cfg
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if strict and keys[-1] not in node and len(keys) == 1:
            raise ConfigError('unknown config key %r (known: %s)' % (keys[-1], ', '.join(sorted(cfg))))
        node[keys[-1]] = value
    return cfg


def config_paths(algo, env_id, config=None):
    """The files merged for (algo, env_id, --config), in order."""
    _, folder, _ = ALGOS[algo]
    paths = [os.path.join(CONFIG_ROOT, folder, 'default.yaml')]
    env_file = os.path.join(CONFIG_ROOT, folder, '%s.yaml' % env_id)
    if os.path.exists(env_file):
        paths.append(env_file)
    if config:
        if os.path.exists(config):
            paths.append(config)
        else:
            profile = os.path.join(CONFIG_ROOT, folder, '%s.%s.yaml' % (env_id, config))
            if not os.path.exists(profile):
                raise ConfigError('--config %r is neither a file nor a packaged profile (%s)' % (config, profile))
            paths.append(profile)
    return paths


def load_config(algo, env_id, config=None, sets=()):
    if algo not in ALGOS:
        raise ConfigError('unknown algorithm %r; choose one of %s' % (algo, ', '.join(sorted(ALGOS))))
    cfg = {}
    for p in config_paths(algo, env_id, config):
        cfg = merge(cfg, read_yaml(p))
    cfg = merge(cfg, ALGOS[algo][2])
    cfg['algo'] = algo
    cfg['env_id'] = env_id
    return apply_sets(cfg, sets)
