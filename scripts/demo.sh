#!/usr/bin/env bash
# The main job on the embedded default world (paper_city): PFACO, smoothed, with a figure.
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-61}"
out="${DEMO_OUT:-demo_plan.png}"
python3 -m pfaco_ros.plan --planner pfaco --smooth --plot "$out"
echo "figure: $out"
