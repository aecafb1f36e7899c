#!/usr/bin/env python3
"""The parameter table of each node's reference page (docs/sim_bridge.md, docs/policy_node.md,
docs/trainer_node.md), written from the table the node declares its parameters from (detctl_ros.params: name,
type, default, range or choices, read-only, description). test/test_docs.py checks the pages agree.

Usage: .venv/bin/python scripts/param_table.py           (print the tables)
       .venv/bin/python scripts/param_table.py --write   (replace them in the pages, between the markers)
"""
import importlib
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
# (node, the node's source, the module holding its table, the table's name)
NODES = [('sim_bridge', 'detctl_ros/sim_bridge_node.py', 'detctl_ros.sim_bridge_params', 'SIM_BRIDGE_PARAMS'),
         ('policy_node', 'detctl_ros/policy_node.py', 'detctl_ros.policy_node_params', 'POLICY_NODE_PARAMS'),
         ('trainer_node', 'detctl_ros/trainer_node.py', 'detctl_ros.trainer_node_params', 'TRAINER_NODE_PARAMS')]
# Each node's reference page, where its table sits between the markers.
DOCS = {name: os.path.join(ROOT, 'docs', name + '.md') for name, _, _, _ in NODES}
BEGIN, END = '<!-- param_table.py: begin -->', '<!-- param_table.py: end -->'


def params_of(node):
    """The node's ParamTable."""
    _, module, name = _entry(node)
    return getattr(importlib.import_module(module), name)


def _entry(node):
    return {n: rest for n, *rest in NODES}[node]


def _cell(text):
    return text.replace('|', '\\|')


def _rule(p):
    """The range or choices cell."""
    if p.choices:
        return ', '.join('`%s`' % c for c in p.choices)
    return '`%s`' % p.range_text() if p.range is not None else ''


def table(node):
    """The markdown lines of one node's parameter table."""
    source, module, name = _entry(node)
    lines = ['Declared by `%s` from `%s` (`%s`); read-only ones are set at start only.'
             % (source, name, module.replace('.', '/') + '.py'),
             '', '| parameter | type | default | range / choices | read-only | meaning |', '|---|---|---|---|---|---|']
    for p in params_of(node):
        default = p.default_doc or '`%s`' % repr(p.default)
        lines.append('| `%s` | %s | %s | %s | %s | %s |' % (p.name, p.type, _cell(default), _cell(_rule(p)),
                                                          'yes' if p.read_only else '', _cell(p.description)))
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
    for node, *_ in NODES:
        if '--write' in sys.argv[1:]:
            write(node)
        else:
            print('\n'.join(['**%s**' % node, ''] + table(node) + ['']))
