#!/usr/bin/env bash
# The driving study of issue 5: PPO on SharedSpace-v0 (paper rules) trained with each forecaster,
# evaluated on the 58 test scenarios (and the 174-episode start-offset protocol), and the across-seed
# summary. Every number of the driving tables (README, docs/driving_study.md) comes from the files this writes.
#
#   SHAREDSPACE_DATA=/dir/with/hbs.csv bash scripts/driving_study.sh            # all runs, then evaluate
#   STEPS=1500000 JOBS="pcg_cached:0 none:0" bash scripts/driving_study.sh     # a subset
#   EVAL_ONLY=1 bash scripts/driving_study.sh                                  # re-evaluate finished runs
#   RULES=highway JOBS="pcg_cached:0" bash scripts/driving_study.sh            # highway-env bicycle ego
#   PREFIX=ppo3m_ STEPS=3000000 JOBS="pcg_cached:0" bash scripts/driving_study.sh  # another study
#   PREFIX=ppo2cpa_ ENV_EXTRA='"observation":{"closest_approach":true}' bash scripts/driving_study.sh
#                                     # ENV_EXTRA: more env-config entries for training (JSON members)
#   PREFIX=ppo2ent_ PPO_FLAGS="--ent-coef 0.01" bash scripts/driving_study.sh
#                                     # PPO_FLAGS: agents.train flags over the study's PPO settings
#
# One run = one process with 8 in-process envs and 1 torch thread (about 1,000 env steps/s on one
# core of the 2-core CI machine, ~25 min for 1.5 M steps). Run two studies side by side with
# disjoint JOBS to use both cores. Runs are resumable: an interrupted run continues with
# `python -m agents.train --resume runs/<name>`.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
STEPS=${STEPS:-1500000}
JOBS=${JOBS:-"pcg_cached:0 pcg_cached:1 pcg_cached:2 none:0 none:1 none:2 constant_velocity:0 constant_velocity:1 constant_velocity:2 ground_truth:0 ground_truth:1 ground_truth:2"}
# paper: the unicycle ego and the paper's rules; highway: highway-env's bicycle ego, other cars collide
RULES=${RULES:-paper}
prefix=${PREFIX:-ppo2_}; [ "$RULES" = paper ] || prefix=${prefix}${RULES}_

for job in $JOBS; do
  fc=${job%%:*}; seed=${job##*:}; name=${prefix}${fc}_s${seed}
  if [ -z "${EVAL_ONLY:-}" ] && [ ! -d "runs/$name/final" ]; then
    if [ -f "runs/$name/checkpoints/latest.json" ]; then
      $PY -m agents.train --resume "runs/$name" --total-timesteps "$STEPS"
    else
      # the study's PPO settings (identical for every recipe) are in scripts/driving_study_ppo.json
      $PY -m agents.train --config scripts/driving_study_ppo.json --run-dir "runs/$name" --rules "$RULES" \
        --env-config "{\"forecaster\":\"$fc\"${ENV_EXTRA:+,$ENV_EXTRA}}" --total-timesteps "$STEPS" --seed "$seed" ${PPO_FLAGS:-}
    fi
  fi
  # the run's config, validation history and training time, committed (runs/ is not)
  if [ -d "runs/$name/final" ]; then $PY scripts/training_record.py "runs/$name"; fi
  # tested with sharedspace_env.forecasters.evaluation_forecaster: online pcg (it sees the ego as a vehicle)
  # for pcg_cached, which is for training speed; the same policies with pcg_cached show the shift
  tested_fc=$($PY -c 'import sys; from sharedspace_env.forecasters import evaluation_forecaster; print(evaluation_forecaster(sys.argv[1]))' "$fc")
  eval_fcs=$fc; [ "$tested_fc" = "$fc" ] || eval_fcs="$tested_fc $fc"
  for eval_fc in $eval_fcs; do
    $PY -m agents.evaluate --policy "runs/$name" --name "${name}_eval-${eval_fc}" --split test --rules "$RULES" \
      --env-config "{\"forecaster\":\"$eval_fc\"}" --start-offsets 5,10,15 --no-progress --out-dir results/agents
  done
done

# across-seed summary of every forecaster that has results (both protocols)
source scripts/seed_groups.sh
study=driving_study; [ "${PREFIX:-ppo2_}" = ppo2_ ] || study=${study}_${PREFIX%_}
[ "$RULES" = paper ] || study=${study}_${RULES}
for suffix in _test _test_offsets; do
  groups=()
  seed_groups "$prefix" "$suffix" "PPO "
  $PY -m agents.evaluate --seeds "${groups[@]}" --out results/agents/${study}${suffix}.md
done
