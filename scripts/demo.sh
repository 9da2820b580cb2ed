#!/usr/bin/env bash
# make demo: the ROS node on the embedded default world (paper_city), unattended.
#   1. start planner_node (the installed executable, as `ros2 run pfaco_ros planner_node`
#      would) with config/planner.yaml, in the background;
#   2. request one plan with plan_client: it prints the length, the convergence iteration
#      and the planning time, and writes a PNG of the path and the convergence curve;
#   3. stop the node with SIGINT and check that it exits with 0.
# Needs the install space on the environment (the Makefile sources install/setup.bash).
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-61}"
out="${DEMO_OUT:-demo_plan.png}"
timeout_s="${DEMO_TIMEOUT:-120}"

prefix="$(python3 -c 'from ament_index_python.packages import get_package_prefix as p
print(p("pfaco_ros"))')"
bin="$prefix/lib/pfaco_ros"
params="$prefix/share/pfaco_ros/config/planner.yaml"
log="$(mktemp "${TMPDIR:-/tmp}/pfaco_demo_node.XXXXXX")"

"$bin/planner_node" --ros-args --params-file "$params" >"$log" 2>&1 &
node=$!
stop_node() {
  if kill -0 "$node" 2>/dev/null; then
    kill -INT "$node" 2>/dev/null || true
    sleep 3
    kill -KILL "$node" 2>/dev/null || true
    wait "$node" 2>/dev/null || true
  fi
}
trap stop_node EXIT

echo "planner_node started (pid $node, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, params $params)"
# The paper's start and goal, which are also paper_city's defaults.
client_rc=0
"$bin/plan_client" --start 1 -4 1 --goal 5 17 3 --timeout "$timeout_s" --plot "$out" \
  || client_rc=$?

# One SIGINT must be enough; never wait forever if it is not (then SIGKILL, exit 1).
kill -INT "$node"
for _ in $(seq 100); do
  kill -0 "$node" 2>/dev/null || break
  sleep 0.1
done
if kill -0 "$node" 2>/dev/null; then
  echo "demo: planner_node still running 10 s after SIGINT; killing it" >&2
  kill -KILL "$node" 2>/dev/null || true
fi
node_rc=0
wait "$node" || node_rc=$?
trap - EXIT
echo "planner_node log:"
sed 's/^/  /' "$log"
rm -f "$log"
if [ "$client_rc" -ne 0 ]; then
  echo "demo: plan_client failed with exit code $client_rc" >&2
  exit 1
fi
if [ "$node_rc" -ne 0 ]; then
  echo "demo: planner_node exited with $node_rc after SIGINT (expected 0)" >&2
  exit 1
fi
echo "planner_node stopped cleanly on SIGINT (exit code 0); figure: $out"
