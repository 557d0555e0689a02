#!/usr/bin/env bash
# Run every benchmark (full versions, under nice: the machine is shared), write
# bench/results/*.json, then regenerate the tables in bench/README.md from them.
#   bench/run_all.sh [--skip-deployment]   (also skips the other benches that launch ROS runs)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
results="$root/bench/results"
mkdir -p "$results"
skip_deployment=0
for arg in "$@"; do
  case "$arg" in
    --skip-deployment) skip_deployment=1 ;;
    *) echo "run_all.sh: unknown argument $arg (expected --skip-deployment)" >&2; exit 2 ;;
  esac
done
benches=(twin_throughput communication peer_disropt tuning message_floor)  # floor: after tuning
# plant_sensing: realtime runs with external plants (8 launches of 20 s, about 5 min).
# discovery (about 3 min, root for its namespaces) and live_view (8 runs of 40 s).
[ "$skip_deployment" = 1 ] || benches+=(deployment plant_sensing discovery live_view)
for bench in "${benches[@]}"; do
  echo "== $bench"
  started=$SECONDS
  nice -n 19 python "$root/bench/$bench.py" --out "$results/$bench.json"
  echo "== $bench done in $((SECONDS - started)) s"
done
python "$root/bench/tables.py" --results "$results" --readme "$root/bench/README.md"
