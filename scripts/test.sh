#!/usr/bin/env bash
# Every test of the project, on a fresh machine: setup, the Rust unit and integration tests
# (they compare against the PyPI fastdtw, onnxruntime and mcap readers through the venv), the
# independent Python reader over the bundled data, and the CI regression run against the
# committed baselines.
set -euo pipefail
cd "$(dirname "$0")/.."

# .venv-torch too (tests/integration/torch_export.rs), chromium (tests/integration/report.rs)
# and slurm-wlm (scripts/slurm/test_array.sh)
bash scripts/setup.sh --torch --browser --slurm

printf '\n== cargo test (%s of disk free)\n' "$(df -h --output=avail . | tail -1 | tr -d ' ')"
cargo test --release

printf '\n== training code (scripts/vlntrain) on fake shards, and the smoke chain\n'
.venv-torch/bin/python scripts/test_vlntrain.py

printf '\n== independent reader over the bundled data\n'
.venv/bin/python scripts/check_format.py episodes

printf '\n== the Slurm job array on a one-node cluster (fake vln, then the real one in 2 shards)\n'
bash scripts/slurm/test_array.sh --real ./target/release/vln

printf '\n== regression check on the CI subset\n'
for agent in oracle random; do
  out=$(./target/release/vln eval --config configs/ci_$agent.toml --quiet --out target/ci-runs)
  dir=$(printf '%s\n' "$out" | sed -n 's/.*results in //p' | tail -1)
  ./target/release/vln regress --baseline results/baselines/ci_$agent.json --run "$dir"
done
echo
echo "tests: all passed"
