#!/usr/bin/env bash
# The predictor study: 3 training seeds of every learned model at the paper's 200 epochs,
# the two fitted baselines, then Table I / II and the protocol measurements. Every number of the
# README's prediction table comes from the files this writes (results/predictor/).
#
#   SHAREDSPACE_DATA=/dir/with/hbs.csv bash studies/predictor/predictor_study.sh   # train what is missing, evaluate
#   MODELS="pcg vanilla-lstm" SEEDS="0" bash studies/predictor/predictor_study.sh      # a subset of the training
#   EVAL_ONLY=1 bash studies/predictor/predictor_study.sh                              # evaluate finished runs only
#   EXTRA_RUNS="social-lstm=runs/social-lstm-s0/best.pt" EVAL_ONLY=1 bash ...  # add rows from elsewhere
#
# One run = one process, 1 torch thread: about 15-17 min for 200 epochs of PV-CG on one core of the
# 2-core machine, 11 min for Vanilla LSTM, 30 min for the Social LSTMs. Runs are resumable (`--resume`,
# bit-identical to an uninterrupted run); a finished run has `done` in its directory. Run two copies
# with disjoint MODELS/SEEDS to use both cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
EPOCHS=${EPOCHS:-200}
R=${RUNS:-runs/e$EPOCHS}
OUT=${OUT:-results/predictor}
MODELS=${MODELS:-"pcg vanilla-lstm p-cg v-cg social-lstm-ttc social-lstm"}
SEEDS=${SEEDS:-"0 1 2"}

if [ -z "${EVAL_ONLY:-}" ]; then
  for m in $MODELS; do
    for s in $SEEDS; do
      d=$R/$m-s$s
      [ -f "$d/done" ] && continue
      $PY -m predictor train --model "$m" --seed "$s" --epochs "$EPOCHS" --out "$d" --resume --no-progress
      touch "$d/done"
    done
  done
  [ -f runs/linear/best.pt ] || $PY -m predictor train --model linear --out runs/linear
  [ -f runs/cv/best.pt ] || $PY -m predictor train --model constant-velocity --out runs/cv   # fits its noise on validation
fi

# one --runs entry per model: MODEL=ckpt_seed0,ckpt_seed1,... (the finished seeds)
runs=(linear=runs/linear/best.pt constant-velocity=runs/cv/best.pt)
seeds_of() { ls -d $R/$1-s*/done 2>/dev/null | sed 's|/done$|/best.pt|' | paste -sd, - || true; }
for m in vanilla-lstm social-lstm social-lstm-ttc p-cg v-cg pcg; do
  ckpts=$(seeds_of $m)
  [ -n "$ckpts" ] && runs+=("$m=$ckpts")
done
runs+=(${EXTRA_RUNS:-})
$PY -m predictor evaluate --runs "${runs[@]}" --out "$OUT" --name tables
# the reference-code protocol switches on PV-CG and Vanilla LSTM (all seeds: does the ordering depend
# on the protocol?), and the paper's independent sampling on PV-CG seed 0
for p in a c d acd; do
  $PY -m predictor evaluate --runs vanilla-lstm=$(seeds_of vanilla-lstm) pcg=$(seeds_of pcg) --protocol $p --out "$OUT" --name protocol-$p
done
$PY -m predictor evaluate --runs pcg=$R/pcg-s0/best.pt --sampling independent --out "$OUT" --name pcg-independent-sampling
$PY -m predictor evaluate --runs pcg=predictor/checkpoints/pv-cg-env-holdout.pt --out "$OUT" --name env-holdout
$PY -m predictor figure --runs linear=runs/linear/best.pt constant-velocity=runs/cv/best.pt vanilla-lstm=$R/vanilla-lstm-s0/best.pt \
  social-lstm-ttc=$R/social-lstm-ttc-s0/best.pt pcg=$R/pcg-s0/best.pt --out "$OUT/figure.png"
