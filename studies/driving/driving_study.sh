#!/usr/bin/env bash
# The driving study: PPO on SharedSpace-v0 trained from a named recipe (agents/recipes/<RECIPE>.json) with
# each forecaster and seed, evaluated on the 58 test scenarios (and the 174-episode start-offset protocol),
# and the across-seed summary. Every number of the driving tables (README, docs/driving_study.md) comes
# from the files this writes (results/agents/).
#
#   SHAREDSPACE_DATA=/dir/with/hbs.csv bash studies/driving/driving_study.sh      # the headline recipe, 12 runs
#   RECIPE=off-path JOBS="pcg_cached:0 none:0" bash studies/driving/driving_study.sh   # a recipe, a subset
#   ADDRESS=ray://head:10001 bash studies/driving/driving_study.sh                # the runs on a Ray cluster
#   PREFIX=ppo2rs_retrained_ JOBS="pcg_cached:2" bash studies/driving/driving_study.sh  # the same recipe, other names
#   ENV_EXTRA='"goal_margin":0.5' PPO_FLAGS="--ent-coef 0.01" ...   # more env-config entries / agents.train flags
#
# RECIPE: a recipe name (default headline-1.5m, the tables' headline); its runs are named
# <prefix><forecaster>_s<seed>, with the prefix the study's recipe list gives it (studies/driving/recipes.py;
# PREFIX overrides). JOBS: forecaster:seed pairs (default: 3 seeds x PCG, none, constant velocity, ground
# truth). STEPS: the total env steps (default: the recipe's). The runs go through `python -m agents.jobs run`
# (the cluster extra, Ray): one task per run with 1 torch thread, as many at once as the local instance has
# CPUs (NUM_CPUS, default all) or on the cluster at ADDRESS. Runs are resumable: run the script again and a
# finished run is not trained again (its test results are written again), a stopped one resumes.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
RECIPE=${RECIPE:-headline-1.5m}
JOBS=${JOBS:-"pcg_cached:0 pcg_cached:1 pcg_cached:2 none:0 none:1 none:2 constant_velocity:0 constant_velocity:1 constant_velocity:2 ground_truth:0 ground_truth:1 ground_truth:2"}
prefix=${PREFIX:-$($PY -m studies.driving.recipes prefix "$RECIPE")}

# the runs: one Ray task each (agents.jobs: a local Ray instance, or a cluster with ADDRESS), resumable; each
# writes its training record (results/agents/training/) and its test results with the forecaster its training
# one stands for (online pcg, which sees the ego as a vehicle, for pcg_cached) and with the training one
mkdir -p runs
jobs_file=runs/jobs_${prefix%_}.json
$PY -m studies.driving.recipes jobs --recipe "$RECIPE" --prefix "$prefix" --jobs "$JOBS" ${STEPS:+--steps "$STEPS"} \
  ${ENV_EXTRA:+--env-extra "$ENV_EXTRA"} ${PPO_FLAGS:+--train-flags "$PPO_FLAGS"} > "$jobs_file"
$PY -m agents.jobs run "$jobs_file" ${ADDRESS:+--address "$ADDRESS"} ${NUM_CPUS:+--num-cpus "$NUM_CPUS"}

# across-seed summary of every forecaster that has results (both protocols)
source studies/driving/seed_groups.sh
study=$($PY -m studies.driving.recipes summary "$prefix" 2>/dev/null || echo "driving_study_${prefix%_}")
for suffix in _test _test_offsets; do
  groups=()
  seed_groups "$prefix" "$suffix" "PPO "
  $PY -m agents.evaluate --seeds "${groups[@]}" --out results/agents/${study}${suffix}.md
done
