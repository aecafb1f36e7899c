"""The package installs both ways: a venv install (ament index under the venv prefix, console scripts on PATH)
and `colcon build` (executables in install/<pkg>/lib/<pkg>/, where `ros2 run` looks)."""
import json
import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from policies.cpu import float_platform
from policies.ship import check_replay

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXES = ('detctl', 'sim_bridge', 'policy_node', 'sim_policy', 'trainer_node')


def _ros2_run(prefix_path, package, exe):
    """What `ros2 run PACKAGE EXE` resolves: the prefix whose ament index lists the package, then lib/<pkg>/<exe>."""
    for prefix in prefix_path.split(os.pathsep):
        if os.path.exists(os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages', package)):
            path = os.path.join(prefix, 'lib', package, exe)
            return path if os.access(path, os.X_OK) else None
    return None


def test_venv_install_registers_in_ament_index():
    from ament_index_python.packages import get_package_share_directory
    share = get_package_share_directory('detctl_ros')
    assert os.path.samefile(share, os.path.join(sys.prefix, 'share', 'detctl_ros'))
    assert os.path.exists(os.path.join(share, 'package.xml'))
    bindir = os.path.dirname(sys.executable)
    for exe in EXES:
        assert os.access(os.path.join(bindir, exe), os.X_OK), exe
    out = subprocess.run([os.path.join(bindir, 'detctl'), '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'train' in out.stdout


def test_test_environment_finds_the_venv_install_with_ros_sourced():
    """With a ROS install sourced (AMENT_PREFIX_PATH=/opt/ros/jazzy) the suite's environment (conftest.py) still
    puts the venv's ament index first, so the test above and package:// names see this checkout's install."""
    code = ('import sys; sys.path.insert(0, "test"); import conftest, os; '
            'from ament_index_python.packages import get_package_prefix; '
            'print(os.environ["AMENT_PREFIX_PATH"]); print(get_package_prefix("detctl_ros"))')
    env = dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(['/opt/ros/jazzy', sys.prefix]))
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    prefix_path, found = out.stdout.split()
    assert prefix_path.split(os.pathsep) == [sys.prefix, '/opt/ros/jazzy']   # prepended once, the rest kept
    assert os.path.samefile(found, sys.prefix)


def test_wheel_carries_ament_index_and_console_scripts(tmp_path):
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps', '--no-build-isolation', REPO,
                    '-w', str(tmp_path)], check=True, timeout=300, capture_output=True)
    (whl,) = [f for f in os.listdir(tmp_path) if f.endswith('.whl')]
    names = zipfile.ZipFile(tmp_path / whl).namelist()
    assert 'detctl_ros-0.1.0.data/data/share/ament_index/resource_index/packages/detctl_ros' in names
    assert 'detctl_ros-0.1.0.data/data/share/detctl_ros/package.xml' in names
    assert 'detctl_ros-0.1.0.data/data/share/detctl_ros/actors/Hopper-v5/weights.safetensors' in names
    assert any(n.startswith('policies/configs/td3/') for n in names)
    entry = zipfile.ZipFile(tmp_path / whl).read('detctl_ros-0.1.0.dist-info/entry_points.txt').decode()
    for exe in EXES:
        assert exe + ' = ' in entry


@pytest.mark.skipif(shutil.which('colcon', path=os.path.dirname(sys.executable)) is None,
                    reason='colcon not installed in this environment')
def test_colcon_build_puts_executables_where_ros2_run_looks(tmp_path):
    src = tmp_path / 'ws' / 'src' / 'detctl_ros'
    files = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard'], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        if os.path.isfile(os.path.join(REPO, f)):
            os.makedirs(os.path.dirname(src / f), exist_ok=True)
            shutil.copy2(os.path.join(REPO, f), src / f)
    colcon = os.path.join(os.path.dirname(sys.executable), 'colcon')
    r = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=tmp_path / 'ws', capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    install = tmp_path / 'ws' / 'install' / 'detctl_ros'
    for exe in EXES:
        assert _ros2_run(str(install), 'detctl_ros', exe), exe
    site = [str(p) for p in install.glob('lib/python3*/site-packages')]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site), AMENT_PREFIX_PATH=str(install))
    # Run from an unrelated directory, so only the installed copy can be imported.
    r = subprocess.run([sys.executable, _ros2_run(str(install), 'detctl_ros', 'detctl'), 'train', '--help'],
                       cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and '--algo' in r.stdout, r.stderr
    r = subprocess.run([sys.executable, '-c', 'import policies.config as c, os; '
                        'print(os.path.exists(os.path.join(c.CONFIG_ROOT, "td3", "default.yaml")))'],
                       cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == 'True', r.stderr
    # the shipped actors are installed into the package's share directory and served by package:// name
    ver = json.load(open(os.path.join(REPO, 'results', 'actors', 'Hopper-v5', 'verification.json')))
    r = subprocess.run([sys.executable, _ros2_run(str(install), 'detctl_ros', 'detctl'), 'eval',
                        'package://detctl_ros/actors/Hopper-v5', '--episodes', '1', '--json'],
                       cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out['checkpoint'] == str(install / 'share' / 'detctl_ros' / 'actors' / 'Hopper-v5')
    ok, how = check_replay(ver, out['returns'][0], float_platform())
    assert ok and len(out['returns']) == 1, how
