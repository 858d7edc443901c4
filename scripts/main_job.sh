#!/usr/bin/env bash
# Install (if needed) and run the main job:
#  1. every reproducible figure and table of the paper -> out/report (report.md, PNGs, report.json);
#  2. the live ROS 2 node graph (plant_sim, acah_controller, kinetosis_estimator, recorder as
#     separate processes over DDS) for one simulated minute in lock-step mode, recorded to an
#     MCAP bag -> out/graph_bag, summary -> out/graph_summary.json;
#  3. the recorded bag scored offline -> out/graph_score.json (equals the live estimator's FMSS).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MPLBACKEND=Agg
# Keep DDS traffic on this machine and off other users' domains.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
K=.venv/bin/kinetosis
mkdir -p out
rm -rf out/report out/graph_bag
"$K" report out/report --cabin config/cabin.yaml
echo "report: out/report/report.md" >&2
"$K" graph --duration 60 --preset new --seed 1 --lockstep --record out/graph_bag --json > out/graph_summary.json
"$K" score out/graph_bag --json > out/graph_score.json
echo "graph bag: out/graph_bag; summary: out/graph_summary.json; offline score: out/graph_score.json" >&2
