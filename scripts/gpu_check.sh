#!/usr/bin/env bash
# GPU check of the MapGR trainer (<= 8 minutes per input on one H100): the paper-size model
# with --device cuda --amp for a few hundred steps, resumed halfway from its checkpoint, first
# on synthetic road scenes through the raster encoder (--input mask), then the paper-size camera
# model on a synthetic nuScenes with rendered 800 x 450 cameras (--input cameras); checks finite
# losses and weights and a falling loss; reports ms/step, samples/s and peak memory. Extra
# arguments go to scripts/gpu_check.py (an --input among them runs that input only), e.g.
#   scripts/gpu_check.sh                      # both GPU checks (300 steps each)
#   scripts/gpu_check.sh --input cameras      # the camera model only
#   scripts/gpu_check.sh --device cpu --tiny --steps 20   # a CPU dry run of the same code
# The JSON reports land in ${OUT:-.}/gpu_check.json and gpu_check_cameras.json.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
OUT_DIR=${OUT:-.}
if [[ " $* " == *" --device cpu "* ]]; then
    defaults=()
else
    defaults=(--device cuda --amp)
fi
if [[ " $* " == *" --input "* ]]; then
    inputs=(given)
else
    inputs=(mask cameras)
fi
for input in "${inputs[@]}"; do
    case $input in
        given) extra=(); report=gpu_check.json ;;
        mask) extra=(--input mask); report=gpu_check.json ;;
        cameras) extra=(--input cameras); report=gpu_check_cameras.json ;;
    esac
    PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} timeout 480 "$PY" scripts/gpu_check.py \
        "${defaults[@]}" "${extra[@]}" --json "$OUT_DIR/$report" "$@"
done
