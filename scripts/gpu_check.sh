#!/usr/bin/env bash
# GPU check of the MapGR trainer (<= 8 minutes on one H100): the paper-size model with
# --device cuda --amp for a few hundred steps on synthetic road scenes, resumed halfway from
# its checkpoint; checks finite losses and weights and a falling loss; reports ms/step,
# samples/s and peak memory. Extra arguments go to scripts/gpu_check.py, e.g.
#   scripts/gpu_check.sh                      # the GPU check (300 steps)
#   scripts/gpu_check.sh --device cpu --tiny --steps 20   # a CPU dry run of the same code
# The JSON report lands in ${OUT:-.}/gpu_check.json.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
OUT_DIR=${OUT:-.}
if [[ " $* " == *" --device cpu "* ]]; then
    defaults=()
else
    defaults=(--device cuda --amp)
fi
PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} timeout 480 "$PY" scripts/gpu_check.py \
    "${defaults[@]}" --json "$OUT_DIR/gpu_check.json" "$@"
