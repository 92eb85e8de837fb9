#!/usr/bin/env bash
# The driving tables of docs/driving_study.md (and the README's): mean ± std over training seeds of every study run's test results,
# one row per (recipe, training forecaster, test forecaster), for both protocols:
# results/agents/driving_tables_test.md (58 scenarios) and driving_tables_test_offsets.md (174); and
# results/agents/failed_scenarios_test.md (which test scenarios the runs fail); and
# results/agents/recipe_differences_test{,_offsets}.md (recipe differences with bootstrap intervals) and
# recipe_differences_forecasters_test{,_offsets}.md (the off-path recipe's forecasters against its PCG + filter); and
# results/agents/readme_tables_test.md (the README's two tables); and
# results/agents/recipe_validation.md (recipes and forecasters on validation, alone and behind the filter); and
# results/agents/ppo_sweep_validation.md (the PPO settings sweep, validation only).
# Reads the result files that scripts/driving_study.sh writes; trains nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
r=results/agents
current="closest-approach columns, no forecast-collision reward, random start frames"  # the README's recipe
# recipe prefix | label
recipes=(
  "ppo2pathsrgm25_|$current, off-path penalty (0.5 per m beyond 2 m of the recorded path), reversing at most 5 km/h, 0.25 m goal margin in training"
  "ppo2path_|$current, off-path penalty (0.5 per m beyond 2 m of the recorded path) in training"
  "ppo2cov_|$current, forecast covariance in the observation"
  "ppo2ent_|$current, entropy coefficient 0.01 (the PPO sweep's setting)"
  "ppo2pos_|$current, plaza-position ego entries"
  "ppo2g30ga_|closest-approach columns, no forecast-collision reward, random start frames, goal-arc ego entries, goal reward 30"
  "ppo2ga_|closest-approach columns, no forecast-collision reward, random start frames, goal-arc ego entries"
  "ppo2g30_|closest-approach columns, no forecast-collision reward, random start frames, goal reward 30"
  "ppo2t3_|closest-approach columns, no forecast-collision reward, random start frames, terminal rewards x3 (goal 30, collisions and leaving -60)"
  "ppo2nrgm25_|closest-approach columns, no forecast-collision reward, random start frames, no reversing, 0.25 m goal margin"
  "ppo2nr_|closest-approach columns, no forecast-collision reward, random start frames, no reversing"
  "ppo2sr_|closest-approach columns, no forecast-collision reward, random start frames, reversing at most 5 km/h"
  "ppo2srgm25_|closest-approach columns, no forecast-collision reward, random start frames, reversing at most 5 km/h, 0.25 m goal margin"
  "ppo2gm_|closest-approach columns, no forecast-collision reward, random start frames, 0.5 m goal margin"
  "ppo2gm25_|closest-approach columns, no forecast-collision reward, random start frames, 0.25 m goal margin"
  "ppo2rs_|$current"
  "ppo2rs_retrained_|$current, seed 2 retrained (session 13, another CPU; not one of the 5 seeds)"
  "ppo2cpa_|closest-approach columns"
  "ppo2cpa_nofcpen_|closest-approach columns, no forecast-collision reward"
  "ppo2_|no closest-approach columns"
  "ppo3m_|no closest-approach columns, 3 M steps"
  "ppo2rs_highway_|highway-env bicycle ego (highway rules), closest-approach columns, no forecast-collision reward, random start frames"
  "ppo2_highway_|highway-env bicycle ego (highway rules), no closest-approach columns"
)
source scripts/seed_groups.sh
for suffix in _test _test_offsets; do
  groups=()
  for entry in "${recipes[@]}"; do
    seed_groups "${entry%%|*}" "$suffix" "${entry#*|}: "
    # without forecasts the forecast-collision term is zero, so the no-forecast runs of the
    # closest-approach recipe are also those of the recipe without that term (same config otherwise)
    if [ "${entry%%|*}" = ppo2cpa_nofcpen_ ]; then
      files=$(ls $r/ppo2cpa_none_s[0-9]*_eval-none${suffix}.json 2>/dev/null | paste -sd, - || true)
      [ -n "$files" ] && groups+=("${entry#*|}: trained with none (the closest-approach recipe's runs), tested with none=$files")
    fi
  done
  # the current recipe's PCG seeds that the safety filter ran behind, without it (like for like)
  files=$(ls $r/ppo2rs_pcg_cached_s[0134]_eval-pcg${suffix}.json 2>/dev/null | paste -sd, - || true)
  [ -n "$files" ] && groups+=("$current: trained with pcg_cached, tested with pcg, seeds 0, 1, 3, 4 (those of the safety filter)=$files")
  $PY -m agents.evaluate --seeds "${groups[@]}" --out $r/driving_tables${suffix}.md > /dev/null
  echo "wrote $r/driving_tables${suffix}.md"
done

# which test scenarios the PCG recipes (and the current recipe's other forecasters) fail, per seed
# (the safety-filter results are the current recipe's policies again, so they are left out of the counts)
$PY scripts/failed_scenarios.py \
  "current=$r/ppo2rs_pcg_cached_s*_eval-pcg_test.csv" \
  "off-path penalty=$r/ppo2path_pcg_cached_s*_eval-pcg_test.csv" \
  "forecast covariance=$r/ppo2cov_pcg_cached_s*_eval-pcg_test.csv" \
  "entropy 0.01=$r/ppo2ent_pcg_cached_s*_eval-pcg_test.csv" \
  "off-path + 5 km/h reverse + 0.25 m margin=$r/ppo2pathsrgm25_pcg_cached_s*_eval-pcg_test.csv" \
  "plaza position=$r/ppo2pos_pcg_cached_s*_eval-pcg_test.csv" \
  "goal arc=$r/ppo2ga_pcg_cached_s*_eval-pcg_test.csv" \
  "goal 30=$r/ppo2g30_pcg_cached_s*_eval-pcg_test.csv" \
  "goal arc + goal 30=$r/ppo2g30ga_pcg_cached_s*_eval-pcg_test.csv" \
  "terminal x3=$r/ppo2t3_pcg_cached_s*_eval-pcg_test.csv" \
  "no reversing=$r/ppo2nr_pcg_cached_s*_eval-pcg_test.csv" \
  "5 km/h reverse + 0.25 m margin=$r/ppo2srgm25_pcg_cached_s*_eval-pcg_test.csv" \
  "current, ground truth=$r/ppo2rs_ground_truth_s*_eval-ground_truth_test.csv" \
  "current, none=$r/ppo2rs_none_s*_eval-none_test.csv" \
  --out $r/failed_scenarios_test.md > /dev/null
echo "wrote $r/failed_scenarios_test.md"

# do the 3-seed PCG recipes (and the current recipe's other forecasters) differ from the current
# recipe beyond scenario and seed noise? (paired two-level bootstrap; reporting only)
for suffix in _test _test_offsets; do
  $PY scripts/recipe_differences.py \
    "current=$r/ppo2rs_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "current + safety filter=$r/ppo2rs_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "forecast covariance=$r/ppo2cov_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "entropy 0.01=$r/ppo2ent_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "entropy 0.01 + safety filter=$r/ppo2ent_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "off-path penalty=$r/ppo2path_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "off-path penalty + safety filter=$r/ppo2path_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "off-path + 5 km/h reverse + 0.25 m margin=$r/ppo2pathsrgm25_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "off-path + 5 km/h reverse + 0.25 m margin + safety filter=$r/ppo2pathsrgm25_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "plaza position=$r/ppo2pos_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "plaza position + safety filter=$r/ppo2pos_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "goal arc=$r/ppo2ga_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "goal 30=$r/ppo2g30_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "goal arc + goal 30=$r/ppo2g30ga_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "terminal x3=$r/ppo2t3_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "no reversing=$r/ppo2nr_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "no reversing + 0.25 m margin=$r/ppo2nrgm25_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "5 km/h reverse=$r/ppo2sr_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "5 km/h reverse + 0.25 m margin=$r/ppo2srgm25_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "0.5 m margin=$r/ppo2gm_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "0.25 m margin=$r/ppo2gm25_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "closest-approach columns, fixed start frame=$r/ppo2cpa_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "fixed start frame, no forecast-collision reward=$r/ppo2cpa_nofcpen_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "first recipe (no closest-approach columns)=$r/ppo2_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "current, ground truth=$r/ppo2rs_ground_truth_s*_eval-ground_truth${suffix}.csv" \
    "current, constant velocity=$r/ppo2rs_constant_velocity_s*_eval-constant_velocity${suffix}.csv" \
    "current, none=$r/ppo2rs_none_s*_eval-none${suffix}.csv" \
    --out $r/recipe_differences${suffix}.md > /dev/null
  echo "wrote $r/recipe_differences${suffix}.md"
  # what the forecasts are worth in the off-path recipe, alone and behind the filter (which checks them)
  p=$r/ppo2path_
  $PY scripts/recipe_differences.py \
    "off-path, PCG + safety filter=${p}pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
    "off-path, ground truth + safety filter=${p}ground_truth_s*_eval-ground_truth-filtered${suffix}.csv" \
    "off-path, constant velocity + safety filter=${p}constant_velocity_s*_eval-constant_velocity-filtered${suffix}.csv" \
    "off-path, none + safety filter=${p}none_s*_eval-none-filtered${suffix}.csv" \
    "off-path, PCG=${p}pcg_cached_s*_eval-pcg${suffix}.csv" \
    "off-path, ground truth=${p}ground_truth_s*_eval-ground_truth${suffix}.csv" \
    "off-path, constant velocity=${p}constant_velocity_s*_eval-constant_velocity${suffix}.csv" \
    "off-path, none=${p}none_s*_eval-none${suffix}.csv" \
    --out $r/recipe_differences_forecasters${suffix}.md > /dev/null
  echo "wrote $r/recipe_differences_forecasters${suffix}.md"
done

# the README's headline and larger-protocol tables, from the tables above and the single-policy results
# (scripts/splice_tables.py README.md copies them in)
$PY scripts/readme_tables.py --results $r

# the validation table of the committed training records, and how validation ranks the recipes
# against test (the older validation_summary.md holds the runs whose directories are gone)
$PY scripts/validation_summary.py --records results/agents/training --out $r/validation_records.md > /dev/null
$PY scripts/val_test_agreement.py --validation $r/validation_summary.md $r/validation_records.md \
  --results $r --out $r/val_test_agreement.md > /dev/null
echo "wrote $r/validation_records.md and $r/val_test_agreement.md"

# the recipes on the validation split (start frames 5, 10, 15 of the 48 validation cars), alone and behind
# the chosen filter setting, against the current recipe behind it (the runs whose directories exist:
# bash scripts/safety_study.sh with VAL_DIR=results/agents/recipe_validation GRID=0.5:0.0 STAGES=validation)
v=$r/safety_validation/ppo2rs_pcg_cached_s; w=$r/recipe_validation/
cell=validation_offsets.csv f=filter-h0.5-m0.0
$PY scripts/recipe_differences.py \
  "current + safety filter (seeds 3, 4)=${v}*_${f}_${cell}" \
  "current (seeds 3, 4)=${v}*_nofilter_${cell}" \
  "current, seed 2 retrained + safety filter=${w}ppo2rs_retrained_pcg_cached_s*_${f}_${cell}" \
  "current, seed 2 retrained=${w}ppo2rs_retrained_pcg_cached_s*_nofilter_${cell}" \
  "off-path penalty + safety filter (seeds 3, 4)=${w}ppo2path_pcg_cached_s*_${f}_${cell}" \
  "off-path penalty (seeds 3, 4)=${w}ppo2path_pcg_cached_s*_nofilter_${cell}" \
  "off-path + 5 km/h reverse + 0.25 m margin + safety filter=${w}ppo2pathsrgm25_pcg_cached_s*_${f}_${cell}" \
  "off-path + 5 km/h reverse + 0.25 m margin=${w}ppo2pathsrgm25_pcg_cached_s*_nofilter_${cell}" \
  "off-path, ground truth + safety filter=${w}ppo2path_ground_truth_s*_${f}_${cell}" \
  "off-path, ground truth=${w}ppo2path_ground_truth_s*_nofilter_${cell}" \
  "off-path, constant velocity + safety filter=${w}ppo2path_constant_velocity_s*_${f}_${cell}" \
  "off-path, constant velocity=${w}ppo2path_constant_velocity_s*_nofilter_${cell}" \
  "off-path, none + safety filter=${w}ppo2path_none_s*_${f}_${cell}" \
  "off-path, none=${w}ppo2path_none_s*_nofilter_${cell}" \
  --out $r/recipe_validation.md > /dev/null
echo "wrote $r/recipe_validation.md"

# the validation-only PPO sweep (scripts/ppo_sweep.py run; its records are in results/agents/sweep)
$PY scripts/ppo_sweep.py table --records $r/sweep --seeds 0 --out $r/ppo_sweep_validation.md > /dev/null
echo "wrote $r/ppo_sweep_validation.md"
