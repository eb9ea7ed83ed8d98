#!/usr/bin/env bash
# The prepared GPU check (one call of the `device` tool, <= 10 minutes): render the training and validation sets on
# the machine's CPU cores (cached under $PLIKS_CACHE), train CONFIG on the GPU for MAX_EPOCHS epochs with
# `python -m pliks_ref train` (bf16 backbone as configured, fused Adam), print the training images/s, then evaluate
# the checkpoint with `python -m pliks_ref eval` on EVAL_N validation crops (seed 10000, never a test seed).
# Usage (device tool):  bash tools/gpu_check.sh [CONFIG] [MAX_EPOCHS] [extra train arguments, e.g. --set n_train=8000]
# The run (log.csv, model.pt), eval.json and gpu_check.log go to $OUT (or runs/gpu when $OUT is unset).
# Tested on CPU by tests/test_train.py::test_gpu_check_script_on_cpu (DEVICE=cpu, seconds of training).
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${1:-small}
EPOCHS=${2:-1}
shift $(( $# > 2 ? 2 : $# ))
OUTDIR=${OUT:-runs/gpu}
DEVICE=${DEVICE:-cuda}
PY=${PYTHON:-python3}
mkdir -p "$OUTDIR"
export PLIKS_CACHE=${PLIKS_CACHE:-/tmp/pliks_cache}
{
if [ "$DEVICE" = cuda ]; then nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true; fi
"$PY" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available())"
# render the training and validation sets with every core (train itself renders with at most 2)
"$PY" -c "
import os, sys
from dataclasses import replace
from pliks_ref.learn.train import CONFIGS, parse_overrides
from pliks_ref.learn.train import dataset_paths
args = sys.argv[2:]
sets = [a[6:] if a.startswith('--set=') else args[i + 1] for i, a in enumerate(args) if a.startswith('--set')]
cfg = replace(CONFIGS[sys.argv[1]], **parse_overrides(sets))
print('data:', *dataset_paths(cfg, workers=max(1, min(16, os.cpu_count() or 1))), flush=True)
" "$CONFIG" "$@"
"$PY" -m pliks_ref train --config "$CONFIG" --device "$DEVICE" --out "$OUTDIR/run" --no-resume --no-progress \
    --max-epochs "$EPOCHS" "$@"
"$PY" - "$OUTDIR/run" <<'EOF'
import csv, sys, torch
ck = torch.load(f"{sys.argv[1]}/model.pt", map_location="cpu", weights_only=True)
with open(f"{sys.argv[1]}/log.csv") as f:
    rows = list(csv.DictReader(f))
images = sum(int(r["steps"]) for r in rows) * ck["config"]["batch_size"]
seconds = sum(float(r["seconds"]) for r in rows)
print(f"training: {len(rows)} epochs, {images} images in {seconds:.1f} s: {images / seconds:.1f} images/s")
EOF
"$PY" -m pliks_ref eval --ckpt "$OUTDIR/run/model.pt" --set wide --n "${EVAL_N:-256}" --seed 10000 \
    --modes are,known > "$OUTDIR/eval.json"
"$PY" -c "import json, sys; from pliks_ref.learn.evaluate import format_table; \
print(format_table(json.load(open(sys.argv[1]))))" "$OUTDIR/eval.json"
} 2>&1 | tee "$OUTDIR/gpu_check.log"
