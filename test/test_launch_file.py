"""The Jazzy launch file cannot run here (ros2 launch is not on PyPI); check what can be checked statically:
it parses, names only executables this package installs, and passes only parameters the nodes declare."""
import ast
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH = os.path.join(REPO, 'launch', 'detctl.launch.py')
sys.path.insert(0, os.path.join(REPO, 'scripts'))
import param_table  # noqa: E402  (the declared parameters, read as the node pages' tables are)

def _declared(exe):
    return set(param_table.params_of(exe).names) | {'use_sim_time'}


def test_launch_file_uses_installed_executables_and_declared_parameters():
    tree = ast.parse(open(LAUNCH).read())
    setup = open(os.path.join(REPO, 'setup.py')).read()
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == 'Node']
    assert len(nodes) == 3
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        assert kw['package'].value == 'detctl_ros'
        exe = kw['executable'].value
        assert "'%s = " % exe in setup, exe
        for d in kw['parameters'].elts:
            for key in d.keys:
                assert key.value in _declared(exe), '%s does not declare %r' % (exe, key.value)


# ---- running what the launch file describes -------------------------------------------------------------
# `launch` / `launch_ros` are not installable here, so the few names the file imports are stood in for by
# recorders (below); what they record is then resolved the way launch_ros does it (launch arguments, python
# expressions, conditions; parameters handed over in a params file, values parsed as YAML) and the nodes are
# started as the real executables over DDS. This catches what the static check cannot: a node that exits on
# the parameters it is given, a follow topic that names the wrong node.

class _Recorded:
    def __init__(self, *args, **kw):
        self.args, self.kw = args, kw


def _launch_stubs():
    import types
    mods = {}
    for name in ('launch', 'launch.actions', 'launch.conditions', 'launch.substitutions', 'launch_ros',
                 'launch_ros.actions', 'launch_ros.parameter_descriptions'):
        mods[name] = types.ModuleType(name)
    mods['launch'].LaunchDescription = type('LaunchDescription', (_Recorded,), {})
    mods['launch.actions'].DeclareLaunchArgument = type('DeclareLaunchArgument', (_Recorded,), {})
    mods['launch.conditions'].IfCondition = type('IfCondition', (_Recorded,), {})
    mods['launch.substitutions'].LaunchConfiguration = type('LaunchConfiguration', (_Recorded,), {})
    mods['launch.substitutions'].PythonExpression = type('PythonExpression', (_Recorded,), {})
    mods['launch_ros.actions'].Node = type('Node', (_Recorded,), {})
    mods['launch_ros.parameter_descriptions'].ParameterValue = type('ParameterValue', (_Recorded,), {})
    return mods


def _resolve(x, args):
    kind = type(x).__name__
    if isinstance(x, str):
        return x
    if kind == 'LaunchConfiguration':
        return args[x.args[0]]
    if kind == 'PythonExpression':
        return str(eval(''.join(_resolve(p, args) for p in x.args[0])))  # noqa: S307 - the launch file's own
    raise TypeError('cannot resolve %r' % (x,))


def launched_nodes(overrides):
    """[(executable, name, namespace, parameters)] the launch file starts with these launch arguments."""
    import importlib.util
    import sys
    import yaml
    saved = {k: sys.modules.get(k) for k in _launch_stubs()}
    sys.modules.update(_launch_stubs())
    try:
        spec = importlib.util.spec_from_file_location('detctl_launch', LAUNCH)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        desc = mod.generate_launch_description()
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    entities = desc.args[0]
    args = {e.args[0]: e.kw['default_value'] for e in entities if type(e).__name__ == 'DeclareLaunchArgument'}
    unknown = set(overrides) - set(args)
    assert not unknown, 'not launch arguments: %s' % unknown
    args.update(overrides)
    out = []
    for n in (e for e in entities if type(e).__name__ == 'Node'):
        cond = n.kw.get('condition')
        if cond is not None and _resolve(cond.args[0], args).lower() not in ('true', '1'):
            continue
        params = {}
        for d in n.kw['parameters']:
            for k, v in d.items():
                if type(v).__name__ == 'ParameterValue':  # value_type=str: the text itself, not YAML
                    assert v.kw == {'value_type': str}, v.kw
                    params[k] = _resolve(v.args[0], args)
                    continue
                text = _resolve(v, args)
                value = yaml.safe_load(text) if text else text  # launch_ros: a substitution's text read as YAML
                params[k] = text if value is None else value
        out.append((n.kw['executable'], n.kw['name'], _resolve(n.kw['namespace'], args), params))
    return out


def test_launch_defaults_start_bridge_and_policy_only():
    nodes = launched_nodes({})
    assert [(exe, name) for exe, name, _, _ in nodes] == [('sim_bridge', 'sim_bridge'), ('policy_node', 'policy_node')]
    assert nodes[0][3] == {'env': 'Hopper-v5', 'env_kwargs': '{}', 'mode': 'lockstep', 'seed': 0,
                           'wait_for_consumers': 0}
    assert nodes[1][3]['mode'] == 'deterministic' and nodes[1][3]['follow_topic'] == ''
    assert nodes[1][3]['use_sim_time'] is True


def test_launch_with_trainer_runs_the_learning_loop_over_topics(tmp_path):
    import yaml
    from node_process import BIN, NodeProcess
    from trainer_harness import Probe
    kwargs = '{"reset_noise_scale": 0.02}'  # the env as the actor was trained on it, to bridge and trainer
    nodes = launched_nodes({'env': 'InvertedPendulum-v5', 'trainer': 'true', 'explore': 'true', 'warmup': '300',
                            'namespace': 'launched', 'run_dir': str(tmp_path / 'run'), 'env_kwargs': kwargs})
    assert [p.get('env_kwargs') for _, _, _, p in nodes] == [kwargs, None, kwargs]
    assert sorted(exe for exe, *_ in nodes) == ['policy_node', 'sim_bridge', 'trainer_node']
    probe = Probe('launch_probe')
    procs = []
    try:
        for exe, name, ns, params in nodes:
            pfile = tmp_path / ('%s.yaml' % name)
            pfile.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
            cmd = [os.path.join(BIN, exe), '--ros-args', '-r', '__node:=' + name, '-r', '__ns:=/' + ns,
                   '--params-file', str(pfile)]
            procs.append(NodeProcess(cmd, tmp_path, name))
        status = '/launched/trainer: source /'
        # the policy loads the trainer's announced actor (follow topic), explores, the bridge steps, and the
        # trainer takes every transition
        ok = probe.spin_until(lambda: probe.value(status, 'received', int, 0) >= 300, 120, procs)
        assert ok, (probe.diag.get(status), [p.text()[-1500:] for p in procs])
        assert probe.value(status, 'missing', int) == 0
        assert 'the first announced checkpoint' in procs[1].text(), procs[1].text()[-2000:]
        # the bridge waited for the trainer (wait_for_consumers): it has the stream from index 0
        assert probe.value(status, 'before_join', int) == 0 and 'consumer(s) after' in procs[0].text()
        # the trainer's actors carry the env_kwargs the launch gave it
        import glob
        import json
        made = sorted(glob.glob(str(tmp_path / 'run' / 'checkpoints' / '*' / 'manifest.json')))
        assert made and json.load(open(made[-1]))['env_kwargs'] == {'reset_noise_scale': 0.02}, made
    finally:
        for p in reversed(procs):
            p.stop()
        probe.close()
