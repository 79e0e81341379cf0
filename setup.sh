#!/usr/bin/env bash
# Set up habitbench on a fresh Debian 12 machine, then run the main job on its defaults.
#
#   ./setup.sh            install everything, then `habitbench run` (MF, regular case, paper
#                         parameters, 2,500 decisions) into runs/first-run-<timestamp>/
#   ./setup.sh --no-run   install only (used by .ci/run)
#
# Installs: Debian's ROS 1 packages (for the optional bridge; robot_state_publisher, rviz and
# xvfb to see the arm in RViz, headless too; python3-tk for render_mode="human"),
# liburdfdom-tools (check_urdf),
# python3-venv; a virtual environment .venv made from /usr/bin/python3 with
# --system-site-packages so Debian's rospy is importable while the venv's own numpy wins;
# habitbench itself (editable) with its dev and ray extras.
set -euo pipefail
cd "$(dirname "$0")"

RUN_MAIN_JOB=1
[[ "${1:-}" == "--no-run" ]] && RUN_MAIN_JOB=0

DEBIAN_PACKAGES=(
  python3 python3-venv python3-dev
  ros-core python3-rospy python3-rosbag python3-roslz4 python3-rostopic python3-rosservice python3-rosmaster
  python3-std-msgs python3-sensor-msgs python3-rosgraph-msgs python3-std-srvs
  liburdfdom-tools
  ros-robot-state-publisher rviz xvfb python3-visualization-msgs python3-geometry-msgs
  python3-tf2-msgs
  python3-tk
)

if command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  [[ "$(id -u)" -ne 0 ]] && SUDO="sudo"
  echo "==> installing Debian packages (ROS 1 bridge, check_urdf, venv)"
  # wait for a concurrent apt (another setup, unattended-upgrades) instead of failing at once
  APT_WAIT=(-o DPkg::Lock::Timeout=600)
  $SUDO apt-get "${APT_WAIT[@]}" update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get "${APT_WAIT[@]}" install -y -qq \
    --no-install-recommends "${DEBIAN_PACKAGES[@]}" >/dev/null
else
  echo "==> no apt-get: skipping Debian packages (the ROS bridge and check_urdf need them)"
fi

PY=/usr/bin/python3
[[ -x "$PY" ]] || PY="$(command -v python3)"
if [[ ! -x .venv/bin/python ]]; then
  echo "==> creating .venv from $PY (with system site packages, for Debian's rospy)"
  "$PY" -m venv --system-site-packages .venv
fi
echo "==> installing habitbench and its Python dependencies"
.venv/bin/python -m pip install -q -e ".[dev,ray]"

if [[ "$RUN_MAIN_JOB" -eq 1 ]]; then
  OUT="runs/first-run-$(date +%Y%m%d-%H%M%S)"
  echo "==> main job: .venv/bin/habitbench run --out $OUT"
  .venv/bin/habitbench run --out "$OUT"
fi
