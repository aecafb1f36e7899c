#!/usr/bin/env bash
# Create or reuse the project's virtualenv with pinned dependencies, then install detctl_ros into it.
# Where ROS 2 Jazzy is already sourced (ROS_DISTRO=jazzy, rclpy importable), the venv sees the system
# site-packages and the ROS wheels are NOT installed over it.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
stamp="$VENV/.detctl_stamp"
shopt -s nullglob
actors=(results/actors/*/manifest.json)   # their weights' sha256 is in the manifest
verified=(results/actors/*/verification.json)   # copied beside them (exact replays per float platform)
want=$(cat requirements.txt requirements-test.txt requirements-ros.txt setup.py package.xml scripts/setup_venv.sh "${actors[@]}" "${verified[@]}" | sha256sum | cut -c1-16)

ros_sourced=0
if [ "${ROS_DISTRO:-}" = "jazzy" ] && "$PYTHON" -c "import rclpy" >/dev/null 2>&1; then
  ros_sourced=1
fi

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want-$ros_sourced" ] && "$VENV/bin/python" -c "import detctl_ros, torch, rclpy" >/dev/null 2>&1; then
  exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
  if [ $ros_sourced = 1 ]; then
    echo "[setup] ROS 2 Jazzy is sourced: venv with --system-site-packages, ROS wheels skipped"
    "$PYTHON" -m venv --system-site-packages "$VENV"
  else
    "$PYTHON" -m venv "$VENV"
  fi
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
reqs=(-r requirements.txt -r requirements-test.txt)
[ $ros_sourced = 1 ] || reqs+=(-r requirements-ros.txt)
"$VENV/bin/python" -m pip install -q "${reqs[@]}"
# Non-editable data files (ament index marker, package.xml) go under the venv prefix; code is editable.
"$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation -e .
# An editable install skips setup.py's data_files; put the same ament index entries under the venv prefix
# that a `pip install .` (or colcon) would, so ament_index_python finds detctl_ros.
prefix=$("$VENV/bin/python" -c "import sys; print(sys.prefix)")
install -D -m 644 resource/detctl_ros "$prefix/share/ament_index/resource_index/packages/detctl_ros"
install -D -m 644 package.xml "$prefix/share/detctl_ros/package.xml"
mkdir -p "$prefix/share/detctl_ros/launch"
cp -f launch/*.py "$prefix/share/detctl_ros/launch/" 2>/dev/null || true
rm -rf "$prefix/share/detctl_ros/actors"   # the shipped actors, as setup.py installs them (package://detctl_ros/actors/<env>)
for m in "${actors[@]}"; do
  d=$(dirname "$m")/ env=$(basename "$(dirname "$m")")
  mkdir -p "$prefix/share/detctl_ros/actors/$env"
  for f in manifest.json weights.safetensors verification.json; do
    if [ -f "$d$f" ]; then cp -f "$d$f" "$prefix/share/detctl_ros/actors/$env/"; fi
  done
done
echo "$want-$ros_sourced" > "$stamp"
echo "[setup] ready: $VENV"
