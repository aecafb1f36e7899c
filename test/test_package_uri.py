"""package://<package>/<path> checkpoint names: resolved through the ament index, refused clearly otherwise."""
import os
import sys

import pytest

from detctl_ros import package_uri


def _index(prefix, package):
    os.makedirs(os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages'), exist_ok=True)
    open(os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages', package), 'w').close()
    share = os.path.join(prefix, 'share', package)
    os.makedirs(os.path.join(share, 'actors', 'Hopper-v5'), exist_ok=True)
    return share


def test_resolves_through_ament_prefix_path_first(tmp_path, monkeypatch):
    a, b = str(tmp_path / 'a'), str(tmp_path / 'b')
    share_a, _ = _index(a, 'pkg'), _index(b, 'pkg')
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([a, b]))
    assert package_uri.resolve('package://pkg/actors/Hopper-v5') == os.path.join(share_a, 'actors', 'Hopper-v5')
    assert package_uri.resolve('package://pkg') == share_a
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.path.join(b, '..', 'a') + os.sep)  # an unnormalised prefix
    assert package_uri.resolve('package://pkg/actors') == os.path.join(share_a, 'actors')
    for plain in ('runs/x/final', '/abs/path', ''):
        assert package_uri.resolve(plain) == plain


def test_refusals_name_the_problem(tmp_path, monkeypatch):
    _index(str(tmp_path), 'pkg')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    with pytest.raises(ValueError, match="package 'other' is in no ament index"):
        package_uri.resolve('package://other/actors')
    with pytest.raises(ValueError, match='no such path'):
        package_uri.resolve('package://pkg/actors/Ant-v5')
    with pytest.raises(ValueError, match='leaves the share directory'):
        package_uri.resolve('package://pkg/../../etc')
    with pytest.raises(ValueError, match='no package name'):
        package_uri.resolve('package:///actors')


def test_venv_install_serves_the_shipped_actors(monkeypatch):
    """setup_venv.sh installs results/actors/ under the venv prefix as setup.py does for colcon; policy_node's
    loader takes the package:// name, and a wrong one fails as a CheckpointError (a refused configure)."""
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)  # the venv's own prefix is searched anyway
    from detctl_ros.policy_node import load_served
    from policies.checkpoint import CheckpointError
    path = package_uri.resolve('package://detctl_ros/actors/Hopper-v5')
    assert path == os.path.join(sys.prefix, 'share', 'detctl_ros', 'actors', 'Hopper-v5')
    served = load_served('package://detctl_ros/actors/Hopper-v5')
    assert served.actor.manifest['env_id'] == 'Hopper-v5'
    with pytest.raises(CheckpointError, match='no such path'):
        load_served('package://detctl_ros/actors/Walker-v5')
