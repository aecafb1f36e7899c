"""The documentation lists what the code declares (pure text checks, no ROS)."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'scripts'))
import param_table  # noqa: E402


def test_parameter_tables_in_the_node_pages_match_the_nodes():
    """Every declare_parameter of the three nodes is in its page (docs/<node>.md) with its default and
    description: regenerate with `scripts/param_table.py --write` after adding or changing one."""
    for node, _ in param_table.NODES:
        assert param_table.documented(node) == param_table.table(node), param_table.DOCS[node]


def test_parameter_extraction_sees_every_declared_parameter():
    """The table reads the calls themselves: each node file's declare_parameter count matches."""
    import ast
    for _, path in param_table.NODES:
        calls = param_table.declare_calls(ast.parse(open(os.path.join(ROOT, path)).read()))
        names = [name for name, _, _ in param_table.parameters(path)]
        assert len(names) == len(calls) == len(set(names)), path  # one literal-named parameter a call
        assert all(desc for _, _, desc in param_table.parameters(path)), path  # each has a description
