"""`package://<package>/<path>` checkpoint names (the ROS URI robot_description meshes and camera_info_url use),
so an installed package's actors are found wherever it was built: `-p checkpoint:=package://detctl_ros/actors/
Hopper-v5` serves the shipped Hopper actor after `colcon build` (setup.py installs results/actors/ there)."""
import os
import sys

SCHEME = 'package://'


def ament_prefixes():
    """Where packages are looked up: AMENT_PREFIX_PATH (a sourced workspace / ROS install), then this Python's
    prefix (a venv install registers the package there, as the PyPI ROS wheels do theirs)."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return prefixes


def resolve(path):
    """A `package://` name -> the file system path under that package's share directory; anything else as is.
    Raises ValueError naming what was searched when the package or the path is not there."""
    if not isinstance(path, str) or not path.startswith(SCHEME):
        return path
    package, _, rest = path[len(SCHEME):].partition('/')
    if not package:
        raise ValueError('%s: no package name (package://<package>/<path>)' % path)
    searched = ament_prefixes()
    for prefix in searched:
        if os.path.isfile(os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages', package)):
            share = os.path.normpath(os.path.join(prefix, 'share', package))
            # lexical check (normpath, not realpath): colcon --symlink-install links into the source tree
            target = os.path.normpath(os.path.join(share, rest))
            if target != share and not target.startswith(share + os.sep):
                raise ValueError('%s: leaves the share directory of %s' % (path, package))
            if not os.path.exists(target):
                raise ValueError('%s: %s has no such path (%s)' % (path, package, target))
            return target
    raise ValueError('%s: package %r is in no ament index searched (%s; source its workspace or set '
                     'AMENT_PREFIX_PATH)' % (path, package, os.pathsep.join(searched)))
