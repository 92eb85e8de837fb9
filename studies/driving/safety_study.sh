#!/usr/bin/env bash
# The forecast safety filter (sharedspace_env.safety.ForecastSafetyFilter) behind trained PCG policies:
# 1. validation: every run without the filter and with each setting of GRID (start frames 5, 10, 15
#    of the 48 validation cars; online PCG forecasts for PCG runs, as in step 3) -> results/agents/safety_validation/;
# 2. choose the setting on validation only (agents.analysis.safety_filter: highest pooled success,
#    ties fewer collisions, then PREFER, then fewer changed actions) -> results/agents/safety_filter_validation.{md,json};
# 3. test: every run with the chosen setting, both protocols -> results/agents/<run>_eval-<fc>-filtered_test{,_offsets}.*
#    where <fc> is the forecaster the run is tested with (pcg for runs trained with pcg_cached; a run
#    trained with none, constant_velocity or ground_truth keeps it, and the filter checks those forecasts)
#    (the same policies without the filter are the <run>_eval-<fc>_* files of studies/driving/driving_study.sh).
# Trains nothing; needs the runs of studies/driving/driving_study.sh in runs/.
#
#   bash studies/driving/safety_study.sh                                   # every ppo2rs_ PCG run found
#   RUNS="ppo2rs_pcg_cached_s3" STAGES="test" bash studies/driving/safety_study.sh
#   VAL_DIR=results/agents/recipe_validation GRID="0.5:0.0" RUNS="..." STAGES=validation bash studies/driving/safety_study.sh
#       (other runs on validation, alone and with the chosen setting, kept apart from the files that chose it)
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
RUNS=${RUNS:-$(cd runs && ls -d ppo2rs_pcg_cached_s[0-9]* 2>/dev/null | tr '\n' ' ')}
GRID=${GRID:-"1.0:0.3 1.0:0.0 0.5:0.3 0.5:0.0"}  # horizon s : margin m
PREFER=${PREFER:-'{"margin": 0.3, "horizon": 1.0}'}  # fixed before any evaluation: the tie-break
STAGES=${STAGES:-"validation select test"}
val=${VAL_DIR:-results/agents/safety_validation}  # the select stage reads every file here
[ -n "$RUNS" ] || { echo "no runs/ppo2rs_pcg_cached_s* run directories (train them with studies/driving/driving_study.sh)" >&2; exit 1; }

evaluate() {  # run split name forecaster [extra args]
  $PY -m agents.evaluate --policy "runs/$1" --split "$2" --name "$3" --env-config "{\"forecaster\":\"$4\"}" \
    --start-offsets 5,10,15 --no-progress "${@:5}" > /dev/null
  echo "evaluated $3 ($2, $4 forecasts)"
}

eval_forecaster() {  # run -> the forecaster it is tested with (sharedspace_env.forecasters.evaluation_forecaster)
  $PY -m studies.driving.recipes tested-forecaster "runs/$1"
}

for stage in $STAGES; do
  case $stage in
    validation)
      for run in $RUNS; do
        fc=$(eval_forecaster "$run")
        [ -f "$val/${run}_nofilter_validation_offsets.json" ] || evaluate "$run" validation "${run}_nofilter" "$fc" --out-dir "$val"
        for hm in $GRID; do
          h=${hm%%:*}; m=${hm##*:}; name=${run}_filter-h${h}-m${m}
          [ -f "$val/${name}_validation_offsets.json" ] || \
            evaluate "$run" validation "$name" "$fc" --out-dir "$val" --safety-filter "{\"margin\": $m, \"horizon\": $h}"
        done
      done ;;
    select)
      $PY -m agents.analysis.safety_filter "$val" --prefer "$PREFER" --out results/agents/safety_filter_validation.md ;;
    test)
      chosen=$($PY -c 'import json; print(json.dumps(json.load(open("results/agents/safety_filter_validation.json"))["chosen"]))')
      # a run trained with another forecaster is tested with it, and the filter checks its forecasts
      for run in $RUNS; do
        fc=$(eval_forecaster "$run"); evaluate "$run" test "${run}_eval-${fc}-filtered" "$fc" --safety-filter "$chosen" --out-dir results/agents
      done ;;
    *) echo "unknown stage $stage (validation, select, test)" >&2; exit 1 ;;
  esac
done
