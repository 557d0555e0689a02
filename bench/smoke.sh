#!/usr/bin/env bash
# CI keeps the benchmarks working: each runs its tiny --smoke version into a temp folder
# (bench/results/ holds the real figures and is left alone).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
run_smoke() {  # run_smoke BENCH: its --smoke version into $tmp; its log's tail if it fails
  # (with its runs' own log tails: discovery.launch_to_end)
  local began=$SECONDS
  python "$root/bench/$1.py" --smoke --out "$tmp/$1.json" >"$tmp/$1.log" 2>&1 \
    || { tail -120 "$tmp/$1.log" >&2; echo "bench smoke: $1 failed" >&2; return 1; }
  echo "bench smoke: $1 ok ($((SECONDS - began)) s)"
}
# The benches that start no DDS participant run beside those that launch nodes.
( for bench in twin_throughput communication peer_disropt message_floor; do run_smoke "$bench" || exit 1; done ) &
no_dds=$!
for bench in deployment codec plant_sensing discovery live_view; do
  run_smoke "$bench" || { kill "$no_dds" 2>/dev/null || true; exit 1; }
done
wait "$no_dds" || exit 1
# The A/B against an older tree, with this tree standing in for it (one short round).
python "$root/bench/lockstep_ab.py" --old-tree "$root" --rounds 1 --ticks 50 \
  --out "$tmp/lockstep_ab.json" >"$tmp/lockstep_ab.log" 2>&1 \
  || { tail -20 "$tmp/lockstep_ab.log" >&2; echo "bench smoke: lockstep_ab failed" >&2; exit 1; }
echo "bench smoke: lockstep_ab ok"
python "$root/bench/tables.py" --results "$tmp" --readme "$tmp/README.md" --top "$tmp/TOP.md" >/dev/null \
  || { echo "bench smoke: tables failed" >&2; exit 1; }
echo "bench smoke: tables ok"
