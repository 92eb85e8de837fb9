#!/usr/bin/env bash
# Every predictor table of docs/predictor_study.md and the README from the runs of studies/predictor/run.sh.
#   bash studies/predictor/tables.sh        (also: bash studies/predictor/run.sh evaluate)
#   PARTS="main robustness cross env readme" bash studies/predictor/tables.sh   # some of them
# Parts (PARTS, default all): main (Tables I/II), robustness (Gaussian and random-walk noise),
# attribution (noise on targets or neighbours only, the noise gain), protocol (the reference-code
# protocol switches, independent sampling), specialist (models trained at one fixed noise level, on
# validation), rotation (the heading prior and the rotation-trained candidate), finetune (pv-cg-rotated fine-tuned on DUT),
# cross (the cross-dataset table), env (the environment's
# forecaster), figure, readme (the README's tables from the result files). A model with no finished
# run is left out of every table.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
R=${RUNS:-runs/predictor}
OUT=${OUT:-results/predictor}
mkdir -p "$OUT"
PARTS=${PARTS:-"main robustness attribution protocol specialist rotation finetune cross env figure readme"}
want() { [[ " $PARTS " == *" $1 "* ]]; }
cm() { echo "$(awk "BEGIN{print $1 * 100}")cm"; }  # 0.02 -> 2cm

seeds() { ls -d $R/$1-s*/history.json 2>/dev/null | sed 's|/history.json$|/best.pt|' | paste -sd, - || true; }
add() { local name=$1 ck; ck=$(seeds "$2"); [ -n "$ck" ] && runs+=("$name=$ck") || true; }

# Tables I / II and the robustness tables: everything trained on HBS, clean (MODEL) and noise-augmented (MODEL@noise)
runs=(linear=$R/hbs/linear/best.pt constant-velocity=$R/hbs/cv/best.pt least-squares=$R/hbs/least-squares/best.pt
      least-squares@noise=$R/hbs-noise/least-squares/best.pt)
for m in vanilla-lstm social-lstm social-lstm-ttc p-cg v-cg pcg; do
  add $m hbs/$m
  add $m@noise hbs-noise/$m
done
# (a noise run also writes its clean level as tables.*: the clean run goes last, so tables.* are its own)
if want robustness; then
  $PY -m predictor evaluate --data hbs --runs "${runs[@]}" --out "$OUT" --name tables --noise 0,0.01,0.02,0.05
  $PY -m predictor evaluate --data hbs --runs "${runs[@]}" --out "$OUT" --name tables --noise 0,0.01,0.02 --noise-model random-walk
fi
if want main; then $PY -m predictor evaluate --data hbs --runs "${runs[@]}" --out "$OUT" --name tables; fi
if want protocol; then
  # the reference-code protocol switches (does the ordering depend on the protocol?) and the paper's independent sampling
  for p in a c d acd; do
    $PY -m predictor evaluate --data hbs --runs vanilla-lstm=$(seeds hbs/vanilla-lstm) pcg=$(seeds hbs/pcg) --protocol $p \
      --out "$OUT" --name protocol-$p
  done
  $PY -m predictor evaluate --data hbs --runs pcg=$R/hbs/pcg-s0/best.pt --sampling independent --out "$OUT" \
    --name pcg-independent-sampling
fi
if want attribution; then
  # whose noise breaks a clean-trained model: the target's own track or its neighbours'
  for who in neighbours targets; do
    $PY -m predictor evaluate --data hbs --runs pcg=$(seeds hbs/pcg) pcg@noise=$(seeds hbs-noise/pcg) \
      constant-velocity=$R/hbs/cv/best.pt --out "$OUT" --name attribution --noise 0,0.01,0.05 --noise-agents $who
  done
  # how strongly each forecast amplifies noise on the target's own track
  $PY -m predictor noise-gain --data hbs --runs pcg=$R/hbs/pcg-s0/best.pt pcg@noise=$R/hbs-noise/pcg-s0/best.pt \
    vanilla-lstm=$R/hbs/vanilla-lstm-s0/best.pt vanilla-lstm@noise=$R/hbs-noise/vanilla-lstm-s0/best.pt \
    least-squares=$R/hbs/least-squares/best.pt least-squares@noise=$R/hbs-noise/least-squares/best.pt \
    --out "$OUT/noise_gain.md"
fi
if want specialist; then
  # the specialist bound: models trained at one fixed sigma, scored on validation at every level (kept and last checkpoints)
  runs=(constant-velocity=$R/hbs/cv/best.pt)
  for s in 0.01 0.02 0.05; do
    cm=$(cm $s)
    [ -f $R/specialist/least-squares-$s/best.pt ] && runs+=("least-squares@$cm=$R/specialist/least-squares-$s/best.pt")
    if [ -f $R/specialist/pcg-$s-s0/history.json ]; then
      runs+=("pcg@$cm-kept=$R/specialist/pcg-$s-s0/best.pt" "pcg@$cm-last=$R/specialist/pcg-$s-s0/last.pt")
    fi
  done
  runs+=("pcg@noise=$R/hbs-noise/pcg-s0/best.pt")
  $PY -m predictor evaluate --data hbs --split val --runs "${runs[@]}" --out "$OUT/augmentation" --name specialist \
    --noise 0,0.01,0.02,0.05 --noise-seed 12345
  # the same PV-CG specialists zero-shot on the DUT test clips (a diagnostic: nothing is chosen on it)
  runs=(constant-velocity=$R/dut/cv/best.pt pcg@noise=$R/hbs-noise/pcg-s0/best.pt)
  for s in 0.01 0.02 0.05; do
    cm=$(cm $s)
    [ -f $R/specialist/pcg-$s-s0/history.json ] && runs+=("pcg@$cm-kept=$R/specialist/pcg-$s-s0/best.pt")
  done
  $PY -m predictor evaluate --data dut --runs "${runs[@]}" --out "$OUT/augmentation" --name specialist_dut
fi
if want rotation; then
  # the heading prior: the noise-trained PV-CG on rotated windows, and the rotation-trained candidate
  # the rule's comparison (seed 0 of each, as pre-registered) on validation; every seed on the test splits
  val=(constant-velocity=$R/hbs/cv/best.pt pcg@noise=$R/hbs-noise/pcg-s0/best.pt)
  [ -f $R/hbs-noise-rotate/pcg-s0/history.json ] && val+=("pcg@noise-rotate=$R/hbs-noise-rotate/pcg-s0/best.pt")
  runs=(constant-velocity=$R/hbs/cv/best.pt pcg@noise=$(seeds hbs-noise/pcg))
  ck=$(seeds hbs-noise-rotate/pcg)
  [ -n "$ck" ] && runs+=("pcg@noise-rotate=$ck")
  for deg in 90 180 270; do  # a diagnostic on the test split: how much the forecasts lean on the plaza's directions
    $PY -m predictor evaluate --data hbs --runs "${runs[@]}" --rotate $deg --out "$OUT/rotation" --name hbs_test_rot$deg
  done
  $PY -m predictor evaluate --data hbs --runs "${runs[@]}" --out "$OUT/rotation" --name hbs_test_rot0
  # the rule (validation only): rotated by a random angle per window, and as recorded, over the selection noise levels
  $PY -m predictor evaluate --data hbs --split val --runs "${val[@]}" --rotate random --noise-seed 12345 \
    --noise 0,0.01,0.02,0.05 --out "$OUT/rotation" --name val_rotated
  $PY -m predictor evaluate --data hbs --split val --runs "${val[@]}" --noise-seed 12345 \
    --noise 0,0.01,0.02,0.05 --out "$OUT/rotation" --name val_recorded
  # reported afterwards, chooses nothing: the DUT test clips, as recorded and rotated by 90 degrees
  dut=(constant-velocity=$R/dut/cv/best.pt "${runs[@]:1}")
  $PY -m predictor evaluate --data dut --runs "${dut[@]}" --out "$OUT/rotation" --name dut_test_rot0
  $PY -m predictor evaluate --data dut --runs "${dut[@]}" --rotate 90 --out "$OUT/rotation" --name dut_test_rot90
fi
if want finetune; then
  # fine-tuning pv-cg-rotated on DUT (docs/predictor_study.md, "Fine-tuning on the new recording"): the rule on the
  # DUT validation clips (mean deterministic ADE over the selection noise levels); the test clips choose nothing
  # (FINETUNE_TEST=0: validation only, to choose the learning rate before any test clip is scored)
  runs=(constant-velocity=$R/dut/cv/best.pt pcg@zero-shot=pv-cg-rotated pcg@hbs+dut-noise=$(seeds both-noise/pcg))
  for lr in 1e-4 3e-4; do add pcg@finetune-lr$lr dut-finetune-lr$lr/pcg; done
  $PY -m predictor evaluate --data dut --split val --runs "${runs[@]}" --noise 0,0.01,0.02,0.05 --noise-seed 12345 \
    --out "$OUT/finetune" --name dut_val
  [ "${FINETUNE_TEST:-1}" = 1 ] && $PY -m predictor evaluate --data dut --runs "${runs[@]}" --noise 0,0.01,0.02,0.05 \
    --out "$OUT/finetune" --name dut_test
fi
if want cross; then
  # the cross-dataset table: trained on HBS, DUT or both, tested on the HBS test split and the DUT test clips
  for test in hbs dut; do
    runs=(linear@hbs=$R/hbs/linear/best.pt constant-velocity@hbs=$R/hbs/cv/best.pt
          linear@dut=$R/dut/linear/best.pt constant-velocity@dut=$R/dut/cv/best.pt
          linear@hbs+dut=$R/hbs-dut/linear/best.pt constant-velocity@hbs+dut=$R/hbs-dut/cv/best.pt
          least-squares@hbs=$R/hbs/least-squares/best.pt least-squares@hbs-noise=$R/hbs-noise/least-squares/best.pt
          least-squares@dut=$R/dut/least-squares/best.pt least-squares@dut-noise=$R/dut-noise/least-squares/best.pt
          least-squares@hbs+dut-noise=$R/hbs-dut-noise/least-squares/best.pt)
    for m in vanilla-lstm pcg; do
      add $m@hbs hbs/$m
      add $m@hbs-noise hbs-noise/$m
      add $m@dut dut/$m
      add $m@dut-noise dut-noise/$m
      add $m@hbs+dut-noise both-noise/$m
    done
    add pcg@hbs-noise-rotate hbs-noise-rotate/pcg
    add pcg@dut-finetune dut-finetune-lr3e-4/pcg  # the learning rate chosen on DUT validation (PARTS=finetune)
    $PY -m predictor evaluate --data $test --runs "${runs[@]}" --out "$OUT" --name cross_$test
  done
  $PY -m studies.predictor.cross_dataset --results "$OUT" --out "$OUT/cross_dataset.md"
fi
if want env; then
  # the environment's forecaster (bundled as pv-cg-env-holdout), clean and under noise
  $PY -m predictor evaluate --data hbs --runs pcg=$R/env-holdout-noise/pcg-s0/best.pt constant-velocity=$R/hbs/cv/best.pt \
    --out "$OUT" --name env-holdout --noise 0,0.01,0.02,0.05
  $PY -m predictor evaluate --data hbs --runs pcg=$R/env-holdout-noise/pcg-s0/best.pt --out "$OUT" --name env-holdout
  $PY -m predictor evaluate --data dut --runs pcg=$R/env-holdout-noise/pcg-s0/best.pt constant-velocity=$R/dut/cv/best.pt \
    --out "$OUT" --name env-holdout_dut
fi
if want figure; then
  $PY -m predictor figure --data hbs --runs linear=$R/hbs/linear/best.pt constant-velocity=$R/hbs/cv/best.pt \
    vanilla-lstm=$R/hbs-noise/vanilla-lstm-s0/best.pt pcg=$R/hbs-noise/pcg-s0/best.pt --out "$OUT/figure.png"
fi
if want readme; then
  # the README's and the report's predictor tables, spliced into both
  $PY -m studies.predictor.readme_tables --results "$OUT" --out "$OUT/readme_tables.md"
  $PY -m studies.driving.tables README.md docs/predictor_study.md
fi
