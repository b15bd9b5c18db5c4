#!/usr/bin/env bash
# GPU check of the real grounding backend (GroundingDINO + SAM 2.1), for whoever has a GPU.
#
#   deploy/gpu_check.sh MODEL_DIR [OUT_DIR] [FRAMES]
#
# MODEL_DIR holds grounding-dino-tiny/ and sam2.1-hiera-tiny/, fetched beforehand (the bench
# never downloads):
#   hf download IDEA-Research/grounding-dino-tiny --local-dir MODEL_DIR/grounding-dino-tiny
#   hf download facebook/sam2.1-hiera-tiny --local-dir MODEL_DIR/sam2.1-hiera-tiny
# Needs a CUDA build of torch in the environment ($NAVPATCH, default .venv/bin/navpatch; the
# Makefile installs the CPU wheel). Runs, all on cuda at 640x480:
#   1. the tiny random models (the cuda code path, no weights involved);
#   2. the defaults (GroundingDINO float32, SAM 2.1 bfloat16), masks compared with float32;
#   3. SAM 2.1 in float32 (the precision baseline);
#   4. SAM 2.1 in float16, masks compared with float32.
# Each run writes OUT_DIR/<run>/grounding.json; a summary line per run goes to stdout.
set -euo pipefail

MODEL_DIR=${1:?usage: deploy/gpu_check.sh MODEL_DIR [OUT_DIR] [FRAMES]}
OUT=${2:-out/gpu_check}
FRAMES=${3:-100}
NAVPATCH=${NAVPATCH:-.venv/bin/navpatch}
PYTHON=${PYTHON:-$(dirname "$NAVPATCH")/python}

for sub in grounding-dino-tiny sam2.1-hiera-tiny; do
  [[ -f "$MODEL_DIR/$sub/config.json" ]] || { echo "missing $MODEL_DIR/$sub (see header)" >&2; exit 2; }
done
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
"$PYTHON" -c 'import torch, sys; ok = torch.cuda.is_available(); print("torch", torch.__version__, "cuda", torch.version.cuda, "available", ok); sys.exit(0 if ok else 3)' \
  || { echo "this torch has no CUDA: install a CUDA build of torch in this environment" >&2; exit 3; }

run() {  # run NAME ARGS...
  local name=$1; shift
  "$NAVPATCH" bench grounding --device cuda --out "$OUT/$name" "$@"
  "$PYTHON" - "$OUT/$name/grounding.json" "$name" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
lat, iou = r["latency_ms"], r["mask_iou_vs_float32"]
agree = "-" if iou is None else "%.3f (min %.3f)" % (iou["mean"], iou["min"])
print("%14s: %s %s total median %.1f / p99 %.1f ms (detector %.1f, segmenter %.1f);"
      " boxes/frame %.0f; mask IoU vs fp32 %s; paper %s ms" % (
          sys.argv[2], r["device_name"], r["dtype"], lat["total"]["median"], lat["total"]["p99"],
          lat["detector"]["median"], lat["segmenter"]["median"], r["boxes_per_frame"]["median"],
          agree, r["paper_ms"]))
PY
}

run tiny --tiny --frames 20
run default --model-dir "$MODEL_DIR" --frames "$FRAMES"
run sam_fp32 --model-dir "$MODEL_DIR" --frames "$FRAMES" --segmenter-dtype float32
run sam_fp16 --model-dir "$MODEL_DIR" --frames "$FRAMES" --segmenter-dtype float16
echo "results under $OUT/"
