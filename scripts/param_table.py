#!/usr/bin/env python3
"""The parameter table of each node's reference page (docs/sim_bridge.md, docs/policy_node.md,
docs/trainer_node.md), read from the node's declare_parameter calls (name, default, description), so the docs
list every parameter a node declares. test/test_docs.py checks they agree.

Usage: .venv/bin/python scripts/param_table.py           (print the tables)
       .venv/bin/python scripts/param_table.py --write   (replace them in the pages, between the markers)
"""
import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODES = [('sim_bridge', 'detctl_ros/sim_bridge_node.py'), ('policy_node', 'detctl_ros/policy_node.py'),
         ('trainer_node', 'detctl_ros/trainer_node.py')]
# Each node's reference page, where its table sits between the markers.
DOCS = {name: os.path.join(ROOT, 'docs', name + '.md') for name, _ in NODES}
BEGIN, END = '<!-- param_table.py: begin -->', '<!-- param_table.py: end -->'


def _description(call):
    """The description of a descriptor argument: d('...'), ro('...') or ParameterDescriptor(description=...)."""
    if not isinstance(call, ast.Call):
        return ''
    for kw in call.keywords:
        if kw.arg == 'description' and isinstance(kw.value, ast.Constant):
            return kw.value.value
    if call.args and isinstance(call.args[0], ast.Constant) and isinstance(call.args[0].value, str):
        return call.args[0].value
    return ''


def declare_calls(tree):
    """Every `<x>.declare_parameter(...)` / `<x>.declare_parameters(...)` call in a module's AST."""
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
            and n.func.attr in ('declare_parameter', 'declare_parameters')]


def parameters(path):
    """[(name, default source text, description)] in declaration order. Only the one-parameter form with a
    literal name is read (all this package uses; test_docs checks no other form appears)."""
    src = open(os.path.join(ROOT, path)).read()
    out = []
    for node in declare_calls(ast.parse(src)):
        if node.func.attr != 'declare_parameter':
            continue
        args = list(node.args) + [None] * 3
        kw = {k.arg: k.value for k in node.keywords}
        name, value, descriptor = args[0] or kw.get('name'), args[1] or kw.get('value'), args[2] or kw.get('descriptor')
        if not (isinstance(name, ast.Constant) and isinstance(name.value, str)):
            continue
        if value is None:
            default = 'none'
        else:
            try:
                ast.literal_eval(value)
                default = ast.get_source_segment(src, value)
            except ValueError:  # e.g. the bridge's joints: the model's, known at start
                default = 'from the model'
        out.append((node.lineno, name.value, default, _description(descriptor)))
    return [p[1:] for p in sorted(out)]


def table(node):
    """The markdown lines of one node's parameter table."""
    path = dict(NODES)[node]
    lines = ['Declared in `%s`.' % path, '', '| parameter | default | meaning |', '|---|---|---|']
    for pname, default, desc in parameters(path):
        lines.append('| `%s` | `%s` | %s |' % (pname, default.replace('|', '\\|'), desc.replace('|', '\\|')))
    return lines


def write(node):
    path = DOCS[node]
    text = open(path).read()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    with open(path + '.tmp', 'w') as f:
        f.write(head + BEGIN + '\n' + '\n'.join(table(node)) + '\n' + END + tail)
    os.replace(path + '.tmp', path)


def documented(node):
    """The lines between the markers of the node's page, as written there."""
    text = open(DOCS[node]).read()
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip('\n').split('\n')


if __name__ == '__main__':
    for node, _ in NODES:
        if '--write' in sys.argv[1:]:
            write(node)
        else:
            print('\n'.join(['**%s**' % node, ''] + table(node) + ['']))
