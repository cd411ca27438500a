#!/usr/bin/env bash
# The GPU check of `[runtime] device = "cuda"` (README "GPU"): one short run on a machine with
# an NVIDIA GPU. It builds nothing and downloads nothing. It needs:
#   - target/release/vln (built elsewhere: `cargo build --release`; or VLN=path),
#   - the onnxruntime-gpu wheel and its CUDA 13 / cuDNN 9 wheels in .venv-gpu
#     (`bash scripts/setup.sh --gpu`, about 2.4 GB), or ORT_DYLIB_PATH at an onnxruntime-gpu
#     `capi` folder whose CUDA libraries the system loader finds,
#   - the scene captures in episodes/scenes (rebuilt here with `vln synth` when absent: no
#     network, about a minute on many cores),
#   - the models: models/trained/etpnav (committed) unless MODELS names another folder.
# It prints the GPU, then per device (cuda first, so a broken setup fails in seconds, then the
# cpu baseline on the same machine): `vln bench encoders` ms per call and per view of each
# per-view encoder, and `vln eval` episodes/s with the ms per planning step of each stage, each
# step's views alone and then batched across IN_FLIGHT episodes (records must be equal).
#
#   bash scripts/gpu_check.sh                      # LIMIT=10 episodes per split, all cores
#   LIMIT=50 THREADS=8 MODELS=models/synthetic DEVICES="cuda cpu" bash scripts/gpu_check.sh
set -euo pipefail
cd "$(dirname "$0")/.."

VLN=${VLN:-./target/release/vln}   # a stripped copy will do (strip -o ...): 16 MB instead of 115
LIMIT=${LIMIT:-10}
THREADS=${THREADS:-$(nproc)}
DEVICES=${DEVICES:-"cuda cpu"}
MODELS=${MODELS:-models/trained/etpnav}
ITERS=${ITERS:-20}
BATCHES=${BATCHES:-1,12,36,384}
IN_FLIGHT=${IN_FLIGHT:-32}         # episodes in flight in the batched run
BATCH_VIEWS=${BATCH_VIEWS:-384}    # most views per batched encoder call
LINGER_MS=${LINGER_MS:-2}          # how long a batch waits for busy episodes
PY=python3
[ -x .venv-gpu/bin/python ] && PY=.venv-gpu/bin/python

fail() { echo "gpu_check: $*" >&2; exit 1; }
step() { printf '\n== %s\n' "$*"; }

[ -x "$VLN" ] || fail "$VLN is missing: build it first (cargo build --release); this script builds nothing"
[ -d "$MODELS" ] || fail "model folder $MODELS is missing"
if [[ " $DEVICES " == *" cuda "* ]] && [ -z "${ORT_DYLIB_PATH:-}" ]; then
  ls .venv-gpu/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so* >/dev/null 2>&1 \
    || fail ".venv-gpu has no onnxruntime-gpu library: run \`bash scripts/setup.sh --gpu\` (needs the network) or set ORT_DYLIB_PATH"
fi

step "machine"
if command -v nvidia-smi >/dev/null 2>&1; then
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
else
  echo "nvidia-smi not found (the CUDA run will say what is missing)"
fi
echo "cores $(nproc), threads $THREADS, episodes per split $LIMIT, models $MODELS"
"$VLN" --version 2>/dev/null || true

step "scene captures"
if ! "$VLN" episodes verify episodes >/dev/null 2>&1; then
  "$VLN" synth --plan configs/synth.toml --out episodes --captures-only
fi
"$VLN" episodes verify episodes | tail -1

# The per-view encoders of the folder (one RGB or depth view in, one feature out).
encoders=()
for m in depth_encoder clip_image dinov2 semantic_encoder lseg_image; do
  [ -f "$MODELS/$m.onnx" ] && encoders+=("$MODELS/$m.onnx")
done

work=$(mktemp -d target/gpu-check.XXXXXX)
trap 'rm -rf "$work"' EXIT
for dev in $DEVICES; do
  step "encoders on $dev (vln bench encoders, batches $BATCHES, $ITERS calls each)"
  if [ ${#encoders[@]} -gt 0 ]; then
    "$VLN" bench encoders "${encoders[@]}" --device "$dev" --batches "$BATCHES" --iters "$ITERS" --threads "$THREADS"
  else
    echo "no per-view encoder in $MODELS"
  fi

  # each step's views alone, then batched across IN_FLIGHT episodes (docs/feature-store.md)
  plain_dir=""
  for mode in plain batched; do
    step "vln eval on $dev, $mode (configs/etpnav_r2r.toml, $MODELS, --limit $LIMIT)"
    cfg="$work/etpnav_${dev}_$mode.toml"
    sed -e "0,/^name = /s|^name = .*|name = \"gpu_check_${dev}_$mode\"|" -e "s|^models = .*|models = \"$MODELS\"|" configs/etpnav_r2r.toml > "$cfg"
    printf '\n[runtime]\nthreads = %s\ndevice = "%s"\n' "$THREADS" "$dev" >> "$cfg"
    [ "$mode" = batched ] && printf 'episodes_in_flight = %s\nencoder_batch_views = %s\nencoder_batch_linger_ms = %s\n' "$IN_FLIGHT" "$BATCH_VIEWS" "$LINGER_MS" >> "$cfg"
    printf '\n[output]\ndir = "%s"\nprint_table = false\n' "$work/runs" >> "$cfg"
    line=$("$VLN" eval --config "$cfg" --limit "$LIMIT" -q | tail -1)
    echo "$line"
    run_dir=${line##*results in }
    "$PY" - "$run_dir" "$plain_dir" <<'EOF'
import json, sys
run, plain = sys.argv[1], sys.argv[2]
s = json.load(open(f"{run}/summary.json"))
rt = s.get("runtime") or {}
print(f"execution provider: {rt.get('execution_provider', '-')} ({rt.get('library', '-')})")
print(f"episodes/s: {s['episodes_per_second']:.2f} ({s['episodes_run']} episodes, {s['wall_seconds']:.1f} s, {s['threads']} threads)")
t = (s.get("agent_stats") or {}).get("timings") or {}
per = t.get("seconds_per_planning_step") or {}
if per:
    print(f"ms per planning step ({t.get('planning_steps')} steps): " + ", ".join(f"{k} {1e3 * v:.2f}" for k, v in sorted(per.items())))
x = ((s.get("agent_stats") or {}).get("feature_cache") or {}).get("cross_episode")
if x:
    print(f"batched encoder calls: {x['model_calls']}, mean {x['mean_batch']:.1f} views ({x['mean_requests_per_call']:.1f} steps) per call, largest {x['max_batch']}; ran because {x['ran_because']}")
if plain:
    lines = lambda d: sorted(open(f"{d}/episodes.jsonl").read().splitlines())
    same = lines(run) == lines(plain)
    print("records equal to the unbatched run: " + ("yes" if same else "NO"))
    if not same:
        sys.exit("gpu_check: batching changed the records")
EOF
    plain_dir=$run_dir
  done
done
