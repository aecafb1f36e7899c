"""Config resolution: typed defaults -> packaged YAML defaults -> per-env file -> --config -> registry overrides
-> --set.

An algorithm whose module defines `CONFIG` (a dataclass whose fields are made with `option`) has typed
configuration: its defaults are the dataclass's, written once; the YAML files override them; the merged result,
`--set` included, is checked against the fields' types and names (`check_config`).
"""
import copy
import dataclasses
import importlib
import os
import typing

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


def option(default, doc, choices=None):
    """A typed config field: its default, one line saying what it does, and for a string its allowed values."""
    meta = {'doc': doc, 'choices': tuple(choices) if choices else None}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass
class RunOptions:
    """The keys every typed algorithm config shares: what to train on, for how long, and the bookkeeping."""
    algo: str = option('', 'algorithm name (set by the CLI)')
    env_id: str = option('', 'Gymnasium environment id (set by the CLI)')
    env_kwargs: dict = option({}, 'keyword arguments for gymnasium.make')
    seed: int = option(0, 'seed of torch, numpy, the env and the replay draws')
    total_steps: int = option(1_000_000, 'env (agent) steps to train for')
    eval_every: int = option(5000, 'env steps between evaluations')
    eval_episodes: int = option(10, 'episodes per evaluation')
    checkpoint_every: int = option(50_000, 'env steps between resumable checkpoints (taken at episode ends)')
    log_every: int = option(1000, 'updates between logged losses')
    threads: int = option(1, 'torch threads for the updates; more than 1 only on cores no other busy process '
                              'uses (each multi-threaded op waits for its slowest thread)')
    tensorboard: bool = option(True, 'write TensorBoard event files beside the CSV logs')
    progress: bool = option(True, 'progress bar on stderr')
    run_dir: str = option('', 'output directory (set by the CLI)')
    resume: typing.Optional[str] = option(None, 'checkpoint to resume from (set by the CLI)')
    command: str = option('', 'the command line that started the run (set by the CLI)')


def config_schema(algo):
    """The algorithm's typed config dataclass, or None where its config is a plain mapping."""
    return getattr(importlib.import_module(ALGOS[algo][0]), 'CONFIG', None)


def defaults(schema):
    return {f.name: (f.default_factory() if f.default is dataclasses.MISSING else f.default)
            for f in dataclasses.fields(schema)}


def _check_type(name, value, kind):
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is typing.Union:  # Optional[...] or a choice of types (e.g. Union[bool, str])
        if value is None and type(None) in args:
            return None
        kinds = [a for a in args if a is not type(None)]
        for k in kinds[:-1]:
            try:
                return _check_type(name, value, k)
            except ConfigError:
                pass
        kind = kinds[-1]
        origin = typing.get_origin(kind)
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():  # 1e6 in YAML or --set
            return int(value)
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind is str:
        if isinstance(value, bool):   # YAML 1.1 reads a bare off / on as a boolean; the user wrote the word
            value = 'on' if value else 'off'
        if isinstance(value, str):
            return value
    elif (origin or kind) in (list, tuple):
        if isinstance(value, (list, tuple)):
            return list(value)
    elif (origin or kind) is dict:
        if isinstance(value, dict):
            return value
    else:
        raise TypeError('config field %s has an unsupported type %r' % (name, kind))
    raise ConfigError('config key %s must be %s, got %r' % (name, getattr(kind, '__name__', kind), value))


def check_config(schema, cfg):
    """A config mapping -> the schema's dataclass; ConfigError on an unknown key or a value of the wrong type."""
    fields = {f.name: f for f in dataclasses.fields(schema)}
    unknown = sorted(set(cfg) - set(fields))
    if unknown:
        raise ConfigError('unknown config key%s %s (known: %s)' % (
            's' if len(unknown) > 1 else '', ', '.join(unknown), ', '.join(sorted(fields))))
    hints = typing.get_type_hints(schema)
    values = {k: _check_type(k, v, hints[k]) for k, v in cfg.items()}
    for k, v in values.items():
        choices = fields[k].metadata.get('choices')
        if choices and v not in choices:
            raise ConfigError('config key %s must be one of %s, got %r' % (k, ' | '.join(choices), v))
    return schema(**values)


def load_config(algo, env_id, config=None, sets=()):
    if algo not in ALGOS:
        raise ConfigError('unknown algorithm %r; choose one of %s' % (algo, ', '.join(sorted(ALGOS))))
    schema = config_schema(algo)
    cfg = defaults(schema) if schema else {}
    for p in config_paths(algo, env_id, config):
        cfg = merge(cfg, read_yaml(p))
    cfg = merge(cfg, ALGOS[algo][2])
    cfg['algo'] = algo
    cfg['env_id'] = env_id
    cfg = apply_sets(cfg, sets)
    if schema:
        cfg = dataclasses.asdict(check_config(schema, cfg))
    return cfg


def describe(algo, env_id, config=None, sets=()):
    """Rows (key, value, type, doc) of the resolved config; type and doc where the algorithm's config is typed."""
    cfg = load_config(algo, env_id, config, sets)
    schema = config_schema(algo)
    fields = {f.name: f for f in dataclasses.fields(schema)} if schema else {}
    hints = typing.get_type_hints(schema) if schema else {}
    rows = []
    for key in sorted(cfg):
        f = fields.get(key)
        kind = hints.get(key)
        name = getattr(kind, '__name__', None) or str(kind).replace('typing.', '') if kind else ''
        doc = f.metadata.get('doc', '') if f else ''
        if f and f.metadata.get('choices'):
            doc += ' (%s)' % ' | '.join(f.metadata['choices'])
        rows.append((key, cfg[key], name, doc))
    return rows


def add_parser(sub):
    p = sub.add_parser('config', help="an algorithm's resolved config: every key with its value, type and doc")
    p.add_argument('algo', help=', '.join(sorted(ALGOS)))
    p.add_argument('--env', required=True, help='Gymnasium env id (its <env>.yaml applies)')
    p.add_argument('--config', help='YAML file or packaged profile, as for detctl train')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    return p


def run(args):
    rows = describe(args.algo, args.env, args.config, args.set)
    width = max(len(r[0]) for r in rows)
    for key, value, kind, doc in rows:
        text = yaml.safe_dump(value, default_flow_style=True, width=1000).strip()
        text = text[:-4].strip() if text.endswith('...') else text
        print('%-*s  %-24s %-8s %s' % (width, key, text, kind, doc))
    return 0
