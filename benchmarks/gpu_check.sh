#!/usr/bin/env bash
# The GPU check in one command (see docs/gpu.md): the CUDA tests (tests/gpu) and every GPU benchmark in
# benchmarks/ that this machine can run, within a time budget of 450 s (8 minutes on one H100 with room to spare):
#
#   bash benchmarks/gpu_check.sh
#
# 1. nvidia-smi, Python / torch / CUDA versions, which optional packages are present;
# 2. python -m pytest tests/gpu -m gpu (tests that need a missing package skip and name it);
# 3. benchmarks/sim.py --cuda, benchmarks/augment.py --device cuda (bf16, then fp32) and benchmarks/iql.py
#    --device cuda, each only where its packages import (else skipped with the reason), each under `timeout`;
# 4. a summary table of every step's status and seconds.
#
# It installs nothing (the GPU image has no package index) and never stops at a failing step. Exit status: 0 when
# every step that ran passed on a CUDA machine; 1 when a step failed or timed out; 2 when no Python with torch was
# found (nothing could be checked); 3 when torch sees no CUDA device (the tests ran and skipped, every benchmark
# was skipped: nothing GPU-related was checked, which on the GPU machine is an error of its own).
# Logs go to "${OUT:-/tmp/gpu_check}" (one <step>.log each, pytest-gpu.xml, summary.txt).
# Settings (environment): OUT; PYTHON (the interpreter, default: the first of python / python3 that imports
# torch); GPU_CHECK_BUDGET_S (total seconds, default 450); GPU_CHECK_EXTRA_PATH (colon-separated folders of
# extra pure-Python packages put on PYTHONPATH, e.g. carried with the working tree: warp-lang (~370 MiB) is too
# large for the 64 MiB that can travel, LeRobot, draccus, diffusers, datasets and gymnasium (~43 MiB without
# __pycache__) are not, though their own dependencies would still have to be on the image).
#
# What a bare PyTorch image (no LeRobot, warp-lang, diffusers, datasets, draccus, gymnasium) can check: the
# U-Net fp32/bf16, image-encoder, random-shift and written-out-Adam tests (those modules import only torch),
# and the world-model test where OpenCV is installed. The simulator tests skip (warp-lang), re-projection and
# the f_model rollout skip (diffusers; the rollout also LeRobot), the IQL training-step tests skip (the iql
# package imports LeRobot), and every benchmark is skipped: sim.py needs warp-lang, augment.py LeRobot and
# diffusers, iql.py LeRobot, gymnasium and d3rlpy's venv. No benchmark in benchmarks/ runs on torch + numpy alone.
# No `set -e`: a failing step is recorded in the summary and the remaining steps still run.
set -u
set -o pipefail

cd "$(dirname "$0")/.." || exit 2
ROOT="$(pwd)"
OUT_DIR="${OUT:-/tmp/gpu_check}"
mkdir -p "$OUT_DIR" || exit 2
BUDGET="${GPU_CHECK_BUDGET_S:-450}"
SECONDS=0

export PYTHONPATH="$ROOT${GPU_CHECK_EXTRA_PATH:+:$GPU_CHECK_EXTRA_PATH}${PYTHONPATH:+:$PYTHONPATH}"
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 MPLBACKEND=Agg WANDB_MODE=disabled PYTHONUNBUFFERED=1

PY=""
for candidate in ${PYTHON:-} python python3; do
  if command -v "$candidate" >/dev/null 2>&1 && "$candidate" -c "import torch" >/dev/null 2>&1; then
    PY="$candidate"
    break
  fi
done

HAVE_TIMEOUT=1
command -v timeout >/dev/null 2>&1 || HAVE_TIMEOUT=0

NAMES=()
STATUSES=()
TIMES=()
FAILED=0

record() {  # record NAME STATUS SECONDS
  NAMES+=("$1")
  STATUSES+=("$2")
  TIMES+=("$3")
}

skip_step() {  # skip_step NAME REASON
  echo
  echo "=== $1: skipped: $2"
  record "$1" "skipped: $2" 0
}

# run_step NAME LIMIT_S COMMAND...: COMMAND under `timeout`, capped by what is left of the budget; its output is
# shown and kept in $OUT_DIR/NAME.log.
run_step() {
  local name="$1" limit="$2"
  shift 2
  local left=$((BUDGET - SECONDS))
  if ((left < 30)); then
    skip_step "$name" "time budget spent (${SECONDS}s of ${BUDGET}s)"
    return
  fi
  ((limit > left - 10)) && limit=$((left - 10))
  local shown="$*"
  echo
  echo "=== $name (limit ${limit}s): ${shown%%$'\n'*}"
  local t0=$SECONDS rc
  if ((HAVE_TIMEOUT)); then
    timeout --kill-after=10 "$limit" "$@" 2>&1 | tee "$OUT_DIR/$name.log"
    rc=${PIPESTATUS[0]}
  else
    "$@" 2>&1 | tee "$OUT_DIR/$name.log"
    rc=${PIPESTATUS[0]}
  fi
  local status
  case "$rc" in
    0) status="ok" ;;
    124 | 137)
      status="TIMEOUT (limit ${limit}s)"
      FAILED=1
      ;;
    *)
      status="FAIL (exit $rc)"
      FAILED=1
      ;;
  esac
  record "$name" "$status" $((SECONDS - t0))
}

# why_not MODULE...: nothing and exit 0 when every module imports; else the first failure, and exit 1
why_not() {
  "$PY" - "$@" 2>/dev/null <<'EOF'
import importlib
import sys

for name in sys.argv[1:]:
    try:
        importlib.import_module(name)
    except Exception as e:  # ImportError, or a package that fails while importing
        print(f"{name} does not import ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
        sys.exit(1)
EOF
}

VERSIONS_PY='
import importlib.metadata as md
import importlib.util
import platform
import sys

import torch

print("python", sys.version.split()[0], "on", platform.platform())
print("torch", torch.__version__, "| CUDA", torch.version.cuda, "| cuDNN", torch.backends.cudnn.version(),
      "| cuda available:", torch.cuda.is_available())
for i in range(torch.cuda.device_count()):
    p = torch.cuda.get_device_properties(i)
    print(f"device {i}: {p.name}, {p.total_memory / 2**30:.1f} GiB, compute capability {p.major}.{p.minor}")
packages = {
    "warp": ["warp-lang"], "lerobot": ["lerobot"], "diffusers": ["diffusers"], "datasets": ["datasets"],
    "draccus": ["draccus"], "gymnasium": ["gymnasium"], "safetensors": ["safetensors"], "triton": ["triton"],
    "cv2": ["opencv-python-headless", "opencv-python", "opencv-contrib-python"], "numpy": ["numpy"],
    "pytest": ["pytest"], "pytest_timeout": ["pytest-timeout"],
}
for module, dists in packages.items():
    if importlib.util.find_spec(module) is None:
        print(f"  {module:<15} MISSING")
        continue
    version = "?"
    for dist in dists:
        try:
            version = md.version(dist)
            break
        except md.PackageNotFoundError:
            pass
    print(f"  {module:<15} {version}")
'

echo "GPU check in $ROOT, outputs in $OUT_DIR, budget ${BUDGET}s"
echo "commit: $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"

# --- 1. the machine ---------------------------------------------------------------------------------------------
if command -v nvidia-smi >/dev/null 2>&1; then
  run_step nvidia-smi 30 nvidia-smi
else
  skip_step nvidia-smi "nvidia-smi not found"
fi
if [[ -z "$PY" ]]; then
  skip_step versions "no python with torch found (set PYTHON)"
  CUDA_OK=0
else
  run_step versions 60 "$PY" -c "$VERSIONS_PY"
  CUDA_OK=0
  "$PY" -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)" >/dev/null 2>&1 && CUDA_OK=1
  ((CUDA_OK)) || echo "NOTE: torch sees no CUDA device: the GPU tests will skip and the benchmarks are skipped"
fi

# --- 2. the GPU tests -------------------------------------------------------------------------------------------
if [[ -z "$PY" ]]; then
  skip_step pytest-gpu "no python with torch"
elif ! reason=$(why_not pytest); then
  skip_step pytest-gpu "$reason"
else
  run_step pytest-gpu 240 "$PY" -m pytest tests/gpu -m gpu -p no:cacheprovider -q \
    --junitxml="$OUT_DIR/pytest-gpu.xml"
fi

# --- 3. the GPU benchmarks --------------------------------------------------------------------------------------
# bench NAME LIMIT_S "MODULES" COMMAND...: run_step, when the budget allows and every module of MODULES imports
bench() {
  local name="$1" limit="$2" reason
  local -a modules
  read -ra modules <<<"$3"
  shift 3
  if [[ -z "$PY" ]] || ((!CUDA_OK)); then
    skip_step "$name" "no CUDA device for torch"
  elif ((BUDGET - SECONDS < 30)); then
    skip_step "$name" "time budget spent (${SECONDS}s of ${BUDGET}s)"
  elif ! reason=$(why_not "${modules[@]}"); then
    skip_step "$name" "$reason"
  else
    run_step "$name" "$limit" "$@"
  fi
}

# the simulator: the batched CUDA cell with 1024 envs (target 1000 transitions/s on one H100), after its CPU modes
if [[ -n "$PY" ]] && ((CUDA_OK)) && why_not warp >/dev/null &&
  ! "$PY" -c "import sys, warp; sys.exit(0 if warp.is_cuda_available() else 1)" >/dev/null 2>&1; then
  skip_step sim-cuda "Warp sees no CUDA device"
else
  bench sim-cuda 150 "warp cv2 lerobot_dough.sim" "$PY" benchmarks/sim.py --cuda --transitions 20
fi
# f_model generation (target: D_model9 in <= 15 min on one H100): bf16 as generation runs it, then fp32
AUGMENT_ARGS=(--device cuda --episodes 16 --batch-size 16)
bench augment-cuda-bf16 90 "diffusers lerobot_dough.augment.model_aug" \
  "$PY" benchmarks/augment.py "${AUGMENT_ARGS[@]}" --bf16
bench augment-cuda-fp32 90 "diffusers lerobot_dough.augment.model_aug" \
  "$PY" benchmarks/augment.py "${AUGMENT_ARGS[@]}"
# IQL steps/s, ours (eager and compiled) against d3rlpy, which lives in its own venv (benchmarks/setup_d3rlpy.sh)
if [[ ! -x .venv-bench/bin/python ]]; then
  skip_step iql-cuda "needs d3rlpy's venv .venv-bench (benchmarks/setup_d3rlpy.sh), which cannot be built here"
else
  bench iql-cuda 200 "gymnasium draccus lerobot_dough.training.fast_train" \
    "$PY" benchmarks/iql.py --device cuda --steps 1000 --compile --skip-lerobot-train
fi
skip_step iql-parity "a quality run (20000 steps per policy): too long for this check"
skip_step others "iql_features.py, dataset.py, game.py: CPU benchmarks"

# --- 4. summary -------------------------------------------------------------------------------------------------
{
  echo
  echo "=== summary (${SECONDS}s of ${BUDGET}s budget)"
  printf '%-20s %8s  %s\n' "step" "seconds" "status"
  for i in "${!NAMES[@]}"; do
    printf '%-20s %8s  %s\n' "${NAMES[$i]}" "${TIMES[$i]}" "${STATUSES[$i]}"
  done
  if [[ -z "$PY" ]]; then
    echo "no Python with torch: nothing was checked (exit 2)"
  elif ((!CUDA_OK)); then
    echo "no CUDA device: nothing GPU-related was checked (exit 3)"
  fi
} | tee "$OUT_DIR/summary.txt"
if ((FAILED)); then
  exit 1
elif [[ -z "$PY" ]]; then
  exit 2
elif ((!CUDA_OK)); then
  exit 3
fi
exit 0
