#!/usr/bin/env bash
# Made docs/images/rviz.png: the bullet sim, robot_state_publisher, a random controller and
# RViz (ros1_bridge/rviz/habitbench.rviz) on a private rosmaster, RViz under Xvfb with Mesa's
# software rendering; the screenshot is grabbed from the virtual display with Pillow.
#   docs/images/rviz_screenshot.sh [PYTHON]     (default: .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY="${1:-.venv/bin/python}"
export ROS_MASTER_URI=http://127.0.0.1:11399 ROS_IP=127.0.0.1 LIBGL_ALWAYS_SOFTWARE=1
export ROS_HOME="$(mktemp -d)"
DISPLAY_NUM=:93
pids=()
cleanup() { for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done; wait || true; }
trap cleanup EXIT
rosmaster --core -p 11399 >/dev/null 2>&1 & pids+=($!)
until rosparam list >/dev/null 2>&1; do sleep 0.2; done
rosparam set use_sim_time true
"$PY" -m habitbench_cli ros sim --backend bullet --seed 0 --mode realtime --rate 0.5 2>"$ROS_HOME/sim.err" & pids+=($!)
until rosparam get robot_description >/dev/null 2>&1; do sleep 0.2; done
/usr/lib/robot_state_publisher/robot_state_publisher & pids+=($!)
Xvfb "$DISPLAY_NUM" -screen 0 900x600x24 >/dev/null 2>&1 & pids+=($!)
sleep 1
DISPLAY="$DISPLAY_NUM" rviz -d ros1_bridge/rviz/habitbench.rviz >"$ROS_HOME/rviz.log" 2>&1 & pids+=($!)
"$PY" -m habitbench_cli ros decide --controller mf --seed 0 \
  2>"$ROS_HOME/decide.err" >/dev/null & pids+=($!)
sleep 25  # RViz starts, subscribes and draws (software rendering is slow)
"$PY" -c "from PIL import ImageGrab; ImageGrab.grab(xdisplay='$DISPLAY_NUM').save('docs/images/rviz.png')"
echo "wrote docs/images/rviz.png (logs in $ROS_HOME)"
