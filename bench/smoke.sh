#!/usr/bin/env bash
# CI keeps the benchmarks working: each runs its tiny --smoke version into a temp folder
# (bench/results/ holds the real figures and is left alone).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for bench in twin_throughput deployment communication peer_disropt codec plant_sensing; do
  python "$root/bench/$bench.py" --smoke --out "$tmp/$bench.json" >"$tmp/$bench.log" 2>&1 \
    || { tail -20 "$tmp/$bench.log" >&2; echo "bench smoke: $bench failed" >&2; exit 1; }
  echo "bench smoke: $bench ok"
done
# The A/B against an older tree, with this tree standing in for it (one short round).
python "$root/bench/lockstep_ab.py" --old-tree "$root" --rounds 1 --ticks 50 \
  --out "$tmp/lockstep_ab.json" >"$tmp/lockstep_ab.log" 2>&1 \
  || { tail -20 "$tmp/lockstep_ab.log" >&2; echo "bench smoke: lockstep_ab failed" >&2; exit 1; }
echo "bench smoke: lockstep_ab ok"
python "$root/bench/tables.py" --results "$tmp" --readme "$tmp/README.md" --top "$tmp/TOP.md" >/dev/null \
  || { echo "bench smoke: tables failed" >&2; exit 1; }
echo "bench smoke: tables ok"
