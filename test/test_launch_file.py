"""The Jazzy launch file cannot run here (ros2 launch is not on PyPI); check what can be checked statically:
it parses, names only executables this package installs, and passes only parameters the nodes declare."""
import ast
import os
import re

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH = os.path.join(REPO, 'launch', 'detctl.launch.py')
NODE_FILES = {'sim_bridge': 'sim_bridge_node.py', 'policy_node': 'policy_node.py', 'trainer_node': 'trainer_node.py'}


def _declared(exe):
    src = open(os.path.join(REPO, 'detctl_ros', NODE_FILES[exe])).read()
    return set(re.findall(r"declare_parameter\(\s*'([a-z_]+)'", src)) | {'use_sim_time'}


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
