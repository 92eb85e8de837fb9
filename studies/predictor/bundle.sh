#!/usr/bin/env bash
# Bundle the noise-augmented PV-CG runs as the package's checkpoints, evaluate them, write the model card.
#   bash studies/predictor/bundle.sh          (NAMES="pv-cg-rotated" evaluates that one only)
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
R=${RUNS:-runs/predictor}
OUT=${OUT:-results/predictor}
cp $R/hbs-noise/pcg-s0/best.pt predictor/checkpoints/pv-cg.pt
cp $R/env-holdout-noise/pcg-s0/best.pt predictor/checkpoints/pv-cg-env-holdout.pt
cp $R/hbs-noise-rotate/pcg-s0/best.pt predictor/checkpoints/pv-cg-rotated.pt   # the rule's seed 0
for name in ${NAMES:-pv-cg pv-cg-env-holdout pv-cg-rotated}; do
  $PY -m predictor evaluate --data hbs --runs pcg=$name constant-velocity=$R/hbs/cv/best.pt --out "$OUT" --name bundled_$name \
    --noise 0,0.01,0.02,0.05
  $PY -m predictor evaluate --data hbs --runs pcg=$name constant-velocity=$R/hbs/cv/best.pt --out "$OUT" --name bundled_$name \
    --noise 0,0.01,0.02 --noise-model random-walk
  $PY -m predictor evaluate --data dut --runs pcg=$name constant-velocity=$R/dut/cv/best.pt --out "$OUT" --name bundled_${name}_dut
done
$PY -m predictor.modelcard --results "$OUT"
