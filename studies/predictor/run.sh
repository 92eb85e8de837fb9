#!/usr/bin/env bash
# The predictor study (docs/predictor_study.md): every learned model trained clean and with the adopted
# noise augmentation on HBS, the baselines, DUT and HBS+DUT training, then the tables.
#
#   SHAREDSPACE_DATA=/dir/with/the/data bash studies/predictor/run.sh train      # train what is missing (resumable)
#   bash studies/predictor/run.sh evaluate                                     # every table in results/predictor/
#   PARALLEL=2 EPOCHS=60 bash studies/predictor/run.sh train                   # the defaults
#
# One run = one process with 1 torch thread; PARALLEL runs side by side. A finished run (history.json
# written) is skipped; a stopped one resumes from its last.pt (bit-identical to an uninterrupted run).
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
EPOCHS=${EPOCHS:-60}
PARALLEL=${PARALLEL:-2}
R=${RUNS:-runs/predictor}
OUT=${OUT:-results/predictor}
# the augmentation adopted on validation (docs/predictor_study.md, "Choosing the augmentation")
AUG="--noise-max 0.06 --noise-min 0.002 --noise-zero-fraction 0.25 --noise-distribution log-uniform"

jobs() {  # one line per training run: DIR ARGS... (most needed first)
  for s in 0 1 2; do
    echo "$R/hbs-noise/pcg-s$s --model pcg --seed $s --epochs $EPOCHS --data hbs $AUG"
    echo "$R/hbs/pcg-s$s --model pcg --seed $s --epochs $EPOCHS --data hbs"
  done
  # the environment's forecaster: trained without the frames any HBS test episode can reach
  echo "$R/env-holdout-noise/pcg-s0 --model pcg --seed 0 --epochs $EPOCHS --data hbs --holdout env-test $AUG"
  for s in 0 1 2; do
    echo "$R/hbs-noise/vanilla-lstm-s$s --model vanilla-lstm --seed $s --epochs $EPOCHS --data hbs $AUG"
    echo "$R/hbs/vanilla-lstm-s$s --model vanilla-lstm --seed $s --epochs $EPOCHS --data hbs"
  done
  for m in pcg vanilla-lstm; do
    for s in 0 1 2; do
      echo "$R/dut-noise/$m-s$s --model $m --seed $s --epochs $EPOCHS --data dut $AUG"
      echo "$R/dut/$m-s$s --model $m --seed $s --epochs $EPOCHS --data dut"
    done
  done
  for m in pcg vanilla-lstm; do
    for s in 0 1 2; do
      echo "$R/both-noise/$m-s$s --model $m --seed $s --epochs $EPOCHS --data hbs+dut $AUG"
    done
  done
  # against the heading prior (docs/predictor_study.md, "The heading prior"): the adopted noise + random rotations
  for s in 0 1 2; do
    echo "$R/hbs-noise-rotate/pcg-s$s --model pcg --seed $s --epochs $EPOCHS --data hbs $AUG --rotate"
  done
  # the specialist bound (docs/predictor_study.md, "Is the robustness target reachable?"): one fixed sigma
  for s in 0.02 0.05 0.01; do
    echo "$R/specialist/pcg-$s-s0 --model pcg --seed 0 --epochs $EPOCHS --data hbs --noise-min $s --noise-max $s --noise-zero-fraction 0 --noise-distribution uniform"
  done
  # fine-tuning the bundled pv-cg-rotated on DUT (docs/predictor_study.md, "Fine-tuning on the new recording"):
  # seed 0 at each learning rate, then seeds 1 and 2 at the one chosen on DUT validation (3e-4)
  for lr in 1e-4 3e-4; do
    echo "$R/dut-finetune-lr$lr/pcg-s0 --model pcg --seed 0 --epochs $EPOCHS --data dut $AUG --rotate --init pv-cg-rotated --lr $lr"
  done
  for s in 1 2; do
    echo "$R/dut-finetune-lr3e-4/pcg-s$s --model pcg --seed $s --epochs $EPOCHS --data dut $AUG --rotate --init pv-cg-rotated --lr 3e-4"
  done
  for m in p-cg v-cg social-lstm-ttc social-lstm; do
    echo "$R/hbs-noise/$m-s0 --model $m --seed 0 --epochs $EPOCHS --data hbs $AUG"
    echo "$R/hbs/$m-s0 --model $m --seed 0 --epochs $EPOCHS --data hbs"
  done
}

train_one() {  # DIR ARGS...: skip a finished run, resume a stopped one
  local dir=$1; shift
  [ -f "$dir/history.json" ] && return 0
  mkdir -p "$(dirname "$dir")"
  local resume=""
  [ -f "$dir/last.pt" ] && resume="--resume"
  $PY -m predictor train --out "$dir" $resume --no-progress "$@" > "$dir.log" 2>&1 && echo "done $dir"
}

baselines() {
  for d in hbs dut hbs+dut; do
    tag=${d/+/-}
    [ -f $R/$tag/linear/best.pt ] || $PY -m predictor train --model linear --out $R/$tag/linear --data $d
    [ -f $R/$tag/cv/best.pt ] || $PY -m predictor train --model constant-velocity --out $R/$tag/cv --data $d   # noise fitted on validation
    [ -f $R/$tag/least-squares/best.pt ] || $PY -m predictor train --model least-squares --out $R/$tag/least-squares --data $d
    [ -f $R/$tag-noise/least-squares/best.pt ] || $PY -m predictor train --model least-squares --out $R/$tag-noise/least-squares --data $d $AUG
  done
  for s in 0.01 0.02 0.05; do  # the linear specialist bound
    [ -f $R/specialist/least-squares-$s/best.pt ] || $PY -m predictor train --model least-squares --data hbs \
      --out $R/specialist/least-squares-$s --noise-min $s --noise-max $s --noise-zero-fraction 0 --noise-distribution uniform
  done
}

case "${1:-}" in
  train)
    baselines
    export -f train_one
    export PY
    jobs | xargs -P "$PARALLEL" -I{} bash -c 'train_one {}'
    ;;
  evaluate)
    bash studies/predictor/tables.sh
    ;;
  jobs) jobs ;;
  *) echo "usage: $0 train|evaluate|jobs" >&2; exit 2 ;;
esac
