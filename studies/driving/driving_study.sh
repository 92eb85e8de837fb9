#!/usr/bin/env bash
# The driving study: PPO on SharedSpace-v0 trained from a named recipe (agents/recipes/<RECIPE>.json) with
# each forecaster and seed, evaluated on the 58 test scenarios (and the 174-episode start-offset protocol),
# and the across-seed summary. Every number of the driving tables (README, docs/driving_study.md) comes
# from the files this writes (results/agents/).
#
#   SHAREDSPACE_DATA=/dir/with/hbs.csv bash studies/driving/driving_study.sh      # the headline recipe, 12 runs
#   RECIPE=off-path JOBS="pcg_cached:0 none:0" bash studies/driving/driving_study.sh   # a recipe, a subset
#   EVAL_ONLY=1 RECIPE=off-path bash studies/driving/driving_study.sh              # re-evaluate finished runs
#   PREFIX=ppo2rs_retrained_ JOBS="pcg_cached:2" bash studies/driving/driving_study.sh  # the same recipe, other names
#   ENV_EXTRA='"goal_margin":0.5' PPO_FLAGS="--ent-coef 0.01" ...   # more env-config entries / agents.train flags
#
# RECIPE: a recipe name (default headline); its runs are named <prefix><forecaster>_s<seed>, with the
# prefix the study's recipe list gives it (studies/driving/recipes.py; PREFIX overrides). JOBS:
# forecaster:seed pairs (default: 3 seeds x PCG, none, constant velocity, ground truth). STEPS: the
# total env steps (default: the recipe's). One run = one process with 8 in-process envs and 1 torch
# thread; run two studies side by side with disjoint JOBS to use both cores. Runs are resumable: an
# interrupted run continues with `python -m agents.train --resume runs/<name>` (this script does that).
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
RECIPE=${RECIPE:-headline}
JOBS=${JOBS:-"pcg_cached:0 pcg_cached:1 pcg_cached:2 none:0 none:1 none:2 constant_velocity:0 constant_velocity:1 constant_velocity:2 ground_truth:0 ground_truth:1 ground_truth:2"}
prefix=${PREFIX:-$($PY -m studies.driving.recipes prefix "$RECIPE")}

for job in $JOBS; do
  fc=${job%%:*}; seed=${job##*:}; name=${prefix}${fc}_s${seed}
  if [ -z "${EVAL_ONLY:-}" ] && [ ! -d "runs/$name/final" ]; then
    if [ -f "runs/$name/checkpoints/latest.json" ]; then
      $PY -m agents.train --resume "runs/$name" ${STEPS:+--total-timesteps "$STEPS"}
    else
      $PY -m agents.train --recipe "$RECIPE" --run-dir "runs/$name" --seed "$seed" \
        --env-config "{\"forecaster\":\"$fc\"${ENV_EXTRA:+,$ENV_EXTRA}}" ${STEPS:+--total-timesteps "$STEPS"} ${PPO_FLAGS:-}
    fi
  fi
  # the run's config, validation history and training time, committed (runs/ is not)
  if [ -d "runs/$name/final" ]; then $PY -m agents.analysis.training_record "runs/$name"; fi
  # tested with the forecaster the training one stands for (sharedspace_env.forecasters.evaluation_forecaster:
  # online pcg, which sees the ego as a vehicle, for pcg_cached); PCG runs also with pcg_cached to show the shift
  tested_fc=$($PY -m studies.driving.recipes tested-forecaster "runs/$name")
  eval_fcs=$fc; [ "$tested_fc" = "$fc" ] || eval_fcs="$tested_fc $fc"
  for eval_fc in $eval_fcs; do
    $PY -m agents.evaluate --policy "runs/$name" --name "${name}_eval-${eval_fc}" --split test \
      --env-config "{\"forecaster\":\"$eval_fc\"}" --start-offsets 5,10,15 --no-progress --out-dir results/agents
  done
done

# across-seed summary of every forecaster that has results (both protocols)
source studies/driving/seed_groups.sh
study=$($PY -m studies.driving.recipes summary "$prefix" 2>/dev/null || echo "driving_study_${prefix%_}")
for suffix in _test _test_offsets; do
  groups=()
  seed_groups "$prefix" "$suffix" "PPO "
  $PY -m agents.evaluate --seeds "${groups[@]}" --out results/agents/${study}${suffix}.md
done
