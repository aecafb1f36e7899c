"""The documentation lists what the code declares (text checks, no ROS graph)."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'scripts'))
import param_table  # noqa: E402 - importable once sys.path names scripts/


def test_parameter_tables_in_the_node_pages_match_the_nodes():
    """Every parameter of the three nodes' tables is in its page (docs/<node>.md) with its type, default, range or
    choices and description: regenerate with `scripts/param_table.py --write` after adding or changing one."""
    for node, *_ in param_table.NODES:
        assert param_table.documented(node) == param_table.table(node), param_table.DOCS[node]


def test_nodes_declare_their_parameters_from_their_tables_only():
    """A node declares no parameter of its own (no declare_parameter call in its source): all come from its one
    table, so the table, the page and `ros2 param list` name the same parameters, each with a description."""
    import ast
    for node, source, _, _ in param_table.NODES:
        tree = ast.parse(open(os.path.join(ROOT, source)).read())
        calls = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                 and n.func.attr in ('declare_parameter', 'declare_parameters')]
        assert not calls, '%s declares parameters outside its table, lines %s' % (source, calls)
        table = param_table.params_of(node)
        assert len(table.names) > 10 and len(set(table.names)) == len(table.names), node
        assert all(p.description for p in table), node


PAGES = ['README.md', 'RESULTS.md', 'benchmarks/README.md'] + sorted(
    os.path.join('docs', f) for f in os.listdir(os.path.join(ROOT, 'docs')) if f.endswith('.md'))


def _slug(heading):
    """GitHub's anchor of a heading: lower case, punctuation dropped (but - and _), spaces to dashes."""
    import re
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def _anchors(path):
    with open(path) as f:
        return {_slug(line.lstrip('#')) for line in f if line.startswith('#') and not line.startswith('#!')}


def test_readme_is_short():
    """The README is the ten-minute page; details belong in docs/."""
    assert os.path.getsize(os.path.join(ROOT, 'README.md')) <= 12 * 1024


def test_relative_links_and_anchors_resolve():
    """Every relative link of the documentation names an existing file, and its #anchor a heading there."""
    import re
    broken = []
    for page in PAGES:
        text = open(os.path.join(ROOT, page)).read()
        text = re.sub(r'```.*?```', '', text, flags=re.S)  # code blocks hold no links
        for target in re.findall(r'\]\(([^)\s]+)\)', text):
            if re.match(r'[a-z]+://', target):
                continue
            file, _, anchor = target.partition('#')
            path = os.path.normpath(os.path.join(ROOT, os.path.dirname(page), file)) if file else \
                os.path.join(ROOT, page)
            if not os.path.exists(path):
                broken.append('%s: %s (no such file)' % (page, target))
            elif anchor and path.endswith('.md') and anchor not in _anchors(path):
                broken.append('%s: %s (no such heading)' % (page, target))
    assert not broken, broken


def test_table_cells_are_short():
    """No hand-written table cell runs past a few lines (the generated parameter tables quote the code)."""
    import re
    long_cells = []
    for page in PAGES:
        generated = False
        for line in open(os.path.join(ROOT, page)):
            generated = (generated or param_table.BEGIN in line) and param_table.END not in line
            if line.startswith('|') and not generated:
                long_cells += ['%s: %s...' % (page, c.strip()[:50])
                               for c in re.split(r'(?<!\\)\|', line.strip())[1:-1] if len(c) > 200]
    assert not long_cells, long_cells
