"""The code base passes its lint: ruff.toml (pyflakes and pycodestyle at 120 columns), ruff pinned in
requirements-test.txt."""
import os
import re
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUFF = shutil.which('ruff', path=os.path.dirname(sys.executable)) or shutil.which('ruff')


@pytest.mark.skipif(RUFF is None, reason='ruff is not installed (requirements-test.txt pins it)')
def test_ruff_passes():
    out = subprocess.run([RUFF, 'check', '--no-cache', '--output-format', 'concise', '.'], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_is_configured_and_pinned():
    assert os.path.exists(os.path.join(ROOT, 'ruff.toml'))
    assert re.search(r'^ruff==\S+$', open(os.path.join(ROOT, 'requirements-test.txt')).read(), re.M)
