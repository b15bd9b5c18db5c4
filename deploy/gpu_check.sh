#!/usr/bin/env bash
# GPU check of the real grounding backend (GroundingDINO + SAM 2.1), for whoever has a GPU.
#
#   deploy/gpu_check.sh [MODEL_DIR|-] [OUT_DIR] [FRAMES]
#
# MODEL_DIR holds grounding-dino-tiny/ and sam2.1-hiera-tiny/, fetched beforehand (the bench
# never downloads):
#   hf download IDEA-Research/grounding-dino-tiny --local-dir MODEL_DIR/grounding-dino-tiny
#   hf download facebook/sam2.1-hiera-tiny --local-dir MODEL_DIR/sam2.1-hiera-tiny
# Without MODEL_DIR (or with "-") the same architectures run at random weights
# (--random-weights: built from their configs, no download; the timing is the real models',
# boxes per frame are capped at the phrase count).
# Needs a CUDA build of torch in the environment ($NAVPATCH, default .venv/bin/navpatch; the
# Makefile installs the CPU wheel). Runs, all on cuda at 640x480:
#   1. the tiny random models (the cuda code path, a smoke test);
#   2. the defaults (GroundingDINO float32, SAM 2.1 bfloat16) for 1, 4 and 8 phrases, masks
#      compared with float32; its 4-phrase median is held against the 40 ms H100 target;
#   3. SAM 2.1 in float32 (the precision baseline), 4 phrases;
#   4. SAM 2.1 in float16, 4 phrases, masks compared with float32;
#   5. the speed-lever sweep (--sweep levers), 4 phrases: TF32, detector bfloat16, torch
#      preprocessing on the GPU, shortest edge 600 and 480, SAM's image encoder on its own CUDA
#      stream, torch.compile, and their combinations (navpatch/bench_levers.py); each
#      configuration's figures land in OUT_DIR/sweep/grounding.json under "sweep".
# Each run writes OUT_DIR/<run>/grounding.json; summary lines go to stdout.
set -euo pipefail

MODEL_DIR=${1:--}
OUT=${2:-out/gpu_check}
FRAMES=${3:-100}
NAVPATCH=${NAVPATCH:-.venv/bin/navpatch}
PYTHON=${PYTHON:-$(dirname "$NAVPATCH")/python}

if [[ "$MODEL_DIR" == "-" ]]; then
  WEIGHTS=(--random-weights)
  echo "no MODEL_DIR: the real architectures at random weights"
else
  for sub in grounding-dino-tiny sam2.1-hiera-tiny; do
    [[ -f "$MODEL_DIR/$sub/config.json" ]] || { echo "missing $MODEL_DIR/$sub (see header)" >&2; exit 2; }
  done
  WEIGHTS=(--model-dir "$MODEL_DIR")
fi
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
"$PYTHON" -c 'import torch, sys; ok = torch.cuda.is_available(); print("torch", torch.__version__, "cuda", torch.version.cuda, "available", ok); sys.exit(0 if ok else 3)' \
  || { echo "this torch has no CUDA: install a CUDA build of torch in this environment" >&2; exit 3; }

run() {  # run NAME ARGS...
  local name=$1; shift
  "$NAVPATCH" bench grounding --device cuda --out "$OUT/$name" "$@"
  "$PYTHON" - "$OUT/$name/grounding.json" "$name" <<'PY'
import json, sys
r, name = json.load(open(sys.argv[1])), sys.argv[2]
iou = r["mask_iou_vs_float32"]
agree = "-" if iou is None else "%.3f (min %.3f)" % (iou["mean"], iou["min"])
print("%s: %s %s, %s weights; mask IoU vs fp32 %s" % (
    name, r["device_name"], r["dtype"], r["models"]["weights"], agree))
for n, p in r["phrases"].items():
    print("  %s phrases (%d tokens): total median %.1f / p99 %.1f ms (detector %.1f, segmenter"
          " %.1f); boxes/frame %.0f" % (
              n, p["tokens"], p["total_ms"]["median"], p["total_ms"]["p99"],
              p["detector_ms"]["median"], p["segmenter_ms"]["median"],
              p["boxes_per_frame"]["median"]))
t = r["target"]
for lever, e in r.get("sweep", {}).items():
    q = e["phrases"].get(str(t["phrases"]))
    if q is not None:
        print("  sweep %-16s %d phrases: total median %.1f ms (detector %.1f, segmenter %.1f) %s" % (
            lever, t["phrases"], q["total_ms"]["median"], q["detector_ms"]["median"],
            q["segmenter_ms"]["median"], e["speed"]))
p = r["phrases"].get(str(t["phrases"]))
if p is not None and name != "tiny":
    ms = p["total_ms"]["median"]
    verdict = "meets" if ms <= t["total_median_ms"] else "misses"
    print("  %d phrases: median %.1f ms %s the %.0f ms %s target (%s; paper %s ms)" % (
        t["phrases"], ms, verdict, t["total_median_ms"], t["device"], r["device_name"],
        r["paper_ms"]))
PY
}

run tiny --tiny --frames 20
run default "${WEIGHTS[@]}" --frames "$FRAMES" --phrases 1,4,8
run sam_fp32 "${WEIGHTS[@]}" --frames "$FRAMES" --phrases 4 --segmenter-dtype float32
run sam_fp16 "${WEIGHTS[@]}" --frames "$FRAMES" --phrases 4 --segmenter-dtype float16
run sweep "${WEIGHTS[@]}" --frames "$FRAMES" --phrases 4 --sweep levers
echo "results under $OUT/"
