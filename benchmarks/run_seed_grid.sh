#!/usr/bin/env bash
# The seed's own view grid (azimuth 0-5-180 x elevation 0-10-90 = 370 views, `--views seed`) for
# the classes the seed also reports (the two walks and the cartwheel), split into one run per
# elevation so that two run at once and each writes its JSON when its 37 views are done; then
# merged into one table and heat map (benchmarks/merge_video_evals.py).
#
#   [JOBS=2] bash benchmarks/run_seed_grid.sh [CONFIG] [KB]      # default: pfv out/kb_eval
#
# CONFIG is a solver preset or TOML; KB the evaluation knowledge base of VIDEO_RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${1:-pfv}
KB=${2:-out/kb_eval}
NAME=$(basename "${CONFIG%.toml}")
OUT=out/eval/seed_grid
mkdir -p "$OUT"
D=../shared/data
export OPENBLAS_NUM_THREADS=1 CONFIG KB NAME OUT D
seq 0 10 90 | xargs -P "${JOBS:-2}" -I{} sh -c '
  nice -n 19 .venv/bin/python -m core evaluate video --kb "$KB" \
    --clips "$D/cmu_bvh/daz/02_01.bvh" "$D/cmu_bvh/daz/07_02.bvh" "$D/cmu_deepmimic/49_06.txt" \
    --views "az0:180:5,el{}" --config "$CONFIG" --noise 0 \
    --json "$OUT/${NAME}_el{}.json" > "$OUT/${NAME}_el{}.log" 2>&1'
.venv/bin/python benchmarks/merge_video_evals.py "$OUT"/"${NAME}"_el*.json \
  --json "$OUT/${NAME}_seed_grid.json" --heatmap "benchmarks/heat_${NAME}_seed_grid.png"
.venv/bin/python benchmarks/merge_video_evals.py "$OUT"/"${NAME}"_el*.json --only 02_01 07_02 \
  --heatmap "benchmarks/heat_${NAME}_seed_grid_walk.png"
