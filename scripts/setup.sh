#!/usr/bin/env bash
# Prepare a fresh machine for `vln`: the Python venv (the PyPI onnxruntime wheel carries
# libonnxruntime.so; the test helpers need mcap, fastdtw, onnx, numpy), the release binary,
# the ONNX stand-in models, a check of the committed trained models, and the scene captures
# (regenerated with `vln synth`, checked against the committed manifest of digests). Every
# step is skipped when its output is already current.
#
#   bash scripts/setup.sh                      # everything the main run and the tests need
#   VLN_REFERENCE_MODELS=1 bash scripts/setup.sh   # also the full-size models (~2 GB, benchmarks)
#   bash scripts/setup.sh --torch              # also .venv-torch (checkpoint export and its test)
#   bash scripts/setup.sh --gpu                # also .venv-gpu (onnxruntime-gpu, for device = "cuda")
#   bash scripts/setup.sh --browser            # also Debian's chromium (the `vln report` browser test)
#   bash scripts/setup.sh --slurm              # also Debian's slurm-wlm (scripts/slurm/test_array.sh)
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }
free_disk() { df -h --output=avail . | tail -1 | tr -d ' '; }
# pip's cache would keep a second copy of every wheel (3 GB for torch's): never used twice here.
pip_install() { "$@" --quiet --disable-pip-version-check --no-cache-dir; }

step "python venv"
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! cmp -s scripts/requirements.txt .venv/.requirements 2>/dev/null; then
  pip_install .venv/bin/pip install -r scripts/requirements.txt
  cp scripts/requirements.txt .venv/.requirements
fi
.venv/bin/python --version

step "vln release binary"
cargo build --release --quiet
VLN=./target/release/vln

step "ONNX models (tiny, synthetic$( [ "${VLN_REFERENCE_MODELS:-0}" = 1 ] && echo ', reference'))"
.venv/bin/python scripts/build_models.py --size tiny
.venv/bin/python scripts/build_models.py --size synthetic
if [ "${VLN_REFERENCE_MODELS:-0}" = 1 ]; then
  .venv/bin/python scripts/build_models.py --size reference
fi

step "trained models (models/trained: committed, checked against their manifest of digests)"
$VLN models verify models/trained

step "scene captures"
# The episodes files are committed; the captures (tens of MB) are rebuilt deterministically.
if ! $VLN episodes verify episodes >/dev/null 2>&1; then
  $VLN synth --plan configs/synth.toml --out episodes --captures-only
fi
$VLN episodes verify episodes

# Opt-in: .venv-torch for scripts/export_checkpoints.py and its check (scripts/check_exports.py,
# tests/integration/torch_export.rs). The PyPI torch wheel brings CUDA libraries: ~5.5 GB.
if [[ " $* " == *" --torch "* ]]; then
  step "torch venv (.venv-torch)"
  if [ ! -x .venv-torch/bin/python ]; then
    python3 -m venv .venv-torch
  fi
  if ! cmp -s scripts/requirements-torch.txt .venv-torch/.requirements 2>/dev/null; then
    echo "installing: about 6 GB, $(free_disk) free"
    pip_install .venv-torch/bin/pip install -r scripts/requirements-torch.txt ||
      { echo "setup.sh: the torch venv did not install; $(free_disk) free now" >&2; exit 1; }
    cp scripts/requirements-torch.txt .venv-torch/.requirements
  fi
  .venv-torch/bin/python -c 'import torch, transformers; print("torch", torch.__version__, "transformers", transformers.__version__)'
fi

# Opt-in: .venv-gpu for `[runtime] device = "cuda"`: the onnxruntime-gpu wheel of the same
# version as the CPU wheel in scripts/requirements.txt (the CPU wheel has no CUDA provider),
# with its `cuda` and `cudnn` extras, the CUDA 13 runtime, cuBLAS, cuFFT, cuRAND, NVRTC and
# cuDNN 9 wheels (vln loads them from here, so only the NVIDIA driver has to be on the machine).
# Its own venv, never .venv: both wheels install the same `onnxruntime` package. About 2.4 GB
# (the onnxruntime-gpu wheel 256 MB, the cuDNN and cuBLAS wheels 500 and 444 MB); no GPU is
# needed to install it.
if [[ " $* " == *" --gpu "* ]]; then
  step "GPU venv (.venv-gpu)"
  ort_version=$(sed -n 's/^onnxruntime==\([0-9.]*\).*/\1/p' scripts/requirements.txt)
  [ -n "$ort_version" ] || { echo "scripts/requirements.txt pins no onnxruntime version" >&2; exit 1; }
  gpu_req="onnxruntime-gpu[cuda,cudnn]==$ort_version"
  if [ ! -x .venv-gpu/bin/python ]; then
    python3 -m venv .venv-gpu
  fi
  if [ "$(cat .venv-gpu/.requirements 2>/dev/null)" != "$gpu_req" ]; then
    pip_install .venv-gpu/bin/pip install "$gpu_req"
    echo "$gpu_req" > .venv-gpu/.requirements
  fi
  # the providers the library was built with (CUDA is listed without a GPU, too)
  .venv-gpu/bin/python -c 'import onnxruntime as o; print("onnxruntime-gpu", o.__version__, o.get_available_providers())'
  ls -d .venv-gpu/lib/python3*/site-packages/onnxruntime/capi
fi

# Opt-in: Debian's chromium for tests/integration/report.rs, which opens a `vln report` page
# headless (console errors, the sort script, a screenshot). Installing needs root (or sudo).
if [[ " $* " == *" --browser "* ]]; then
  step "chromium (headless browser test)"
  if ! command -v chromium >/dev/null 2>&1; then
    sudo_=""
    [ "$(id -u)" = 0 ] || sudo_="sudo -n"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq chromium >/dev/null
  fi
  chromium --version 2>/dev/null | head -1
fi

# Opt-in: Debian's slurm-wlm (slurmctld, slurmd, munge) for scripts/slurm/test_array.sh, which
# starts a one-node cluster here and submits the job array through it. Needs root (or sudo).
if [[ " $* " == *" --slurm "* ]]; then
  step "slurm-wlm (one-node cluster test)"
  if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
    sudo_=""
    [ "$(id -u)" = 0 ] || sudo_="sudo -n"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq slurm-wlm >/dev/null
  fi
  dpkg-query -W -f '${Package} ${Version}\n' slurm-wlm   # (sbatch --version needs a cluster config)
fi
