#!/usr/bin/env bash
# The main job: set up when needed, run the paper's example with the tuned parameters
# (scenarios/paper_example_tuned.yaml, made by etoc tune) as a distributed ROS 2 system
# (supervisor + one process per agent, lockstep clock), inspect the recorded bag and print
# per-agent message counts next to the in-process twin's, then write a report with figures.
#   scripts/demo.sh [SCENARIO] [launch.sh options...]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
scenario="${1:-$root/scenarios/paper_example_tuned.yaml}"
[ $# -gt 0 ] && shift
out="$root/runs/demo-$(date +%Y%m%d-%H%M%S)"
"$root/scripts/launch.sh" "$scenario" --out "$out" "$@"
etoc inspect "$out/bag" --twin
etoc report "$out/bag" --out "$out/report"
echo "demo: bag in $out/bag, logs in $out/logs"
echo "demo: report in $out/report/report.md, figures $out/report/{z,y,u,events,intervals}.png"
