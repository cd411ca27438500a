#!/usr/bin/env bash
# 1 -> 2 worker threads, with the machine's own ceiling beside it (README, benchmarks). Each
# round runs the config's first LIMIT episodes per split three ways: one process with 1 thread,
# one with 2, and two 1-thread processes side by side. Printed per round: wall seconds and the
# encoders' seconds per planning step (agent_stats.timings) of each. If two separate processes
# slow each other as much as two threads of one run do, the shortfall from 2x is the machine's
# (shared caches, memory bandwidth, clocks), not the runner's.
#
#   bash scripts/bench_threads.sh [CONFIG] [ROUNDS] [LIMIT]   # default: configs/etpnav_r2r.toml with models/synthetic, 6, 8
set -euo pipefail
cd "$(dirname "$0")/.."
VLN=${VLN:-./target/release/vln}
rounds=${2:-6}
limit=${3:-8}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
if [ -n "${1:-}" ]; then
  cfg=$1
else
  cfg=$tmp/etpnav_synthetic.toml
  sed 's#^models = .*#models = "models/synthetic"#' configs/etpnav_r2r.toml > "$cfg"
fi
figures() {  # wall s, encoder ms per planning step of the run folder under $1
  python3 - "$1" <<'EOF'
import glob, json, sys
s = json.load(open(glob.glob(sys.argv[1] + "/*/summary.json")[0]))
t = s["agent_stats"]["timings"]
print(f"{s['wall_seconds']:.2f} {1000 * t['seconds_per_planning_step']['encoders']:.1f}")
EOF
}
run() { "$VLN" eval --config "$cfg" --threads "$1" --limit "$limit" --out "$2" -q >/dev/null; }
echo "| round | 1 thread: wall s, encoder ms/step | 2 threads | side by side A | side by side B | speedup |"
echo "|---:|---|---|---|---|---:|"
for r in $(seq "$rounds"); do
  rm -rf "$tmp"/run-*
  run 1 "$tmp/run-1"
  run 2 "$tmp/run-2"
  run 1 "$tmp/run-a" & run 1 "$tmp/run-b"; wait
  one=$(figures "$tmp/run-1"); two=$(figures "$tmp/run-2")
  speedup=$(python3 -c "print(f'{${one%% *} / ${two%% *}:.2f}x')")
  echo "| $r | $one | $two | $(figures "$tmp/run-a") | $(figures "$tmp/run-b") | $speedup |"
done
