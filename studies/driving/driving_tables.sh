#!/usr/bin/env bash
# The driving tables of docs/driving_study.md (and the README's): mean ± std over training seeds of every study run's test results,
# one row per (recipe, training forecaster, test forecaster), for both protocols:
# results/agents/driving_tables_test.md (58 scenarios) and driving_tables_test_offsets.md (174); and
# results/agents/failed_scenarios_test.md (which test scenarios the runs fail); and
# results/agents/recipe_differences_test{,_offsets}.md (recipe differences with bootstrap intervals) and
# recipe_differences_forecasters_test{,_offsets}.md (the off-path recipe's forecasters against its PCG + filter); and
# results/agents/readme_tables_test.md (the README's two tables); and
# results/agents/longer_training.md (the 10 M / 40 M-step runs and the budget rule); and
# results/agents/recipe_validation.md (recipes and forecasters on validation, alone and behind the filter); and
# results/agents/ppo_sweep_validation.md (the PPO settings sweep, validation only).
# Reads the result files that studies/driving/driving_study.sh writes; trains nothing.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
r=results/agents
# recipe prefix | row label, in table order (studies/driving/recipes.py)
recipes=()
while IFS= read -r line; do recipes+=("$line"); done < <($PY -m studies.driving.recipes labels)
headline="closest-approach columns, no forecast-collision reward, random start frames"  # the headline recipe's label
source studies/driving/seed_groups.sh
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
  # the headline recipe's PCG seeds that the safety filter ran behind, without it (like for like)
  files=$(ls $r/ppo2rs_pcg_cached_s[0134]_eval-pcg${suffix}.json 2>/dev/null | paste -sd, - || true)
  [ -n "$files" ] && groups+=("$headline: trained with pcg_cached, tested with pcg, seeds 0, 1, 3, 4 (those of the safety filter)=$files")
  $PY -m agents.evaluate --seeds "${groups[@]}" --out $r/driving_tables${suffix}.md > /dev/null
  echo "wrote $r/driving_tables${suffix}.md"
done

# which test scenarios the PCG recipes (and the headline recipe's other forecasters) fail, per seed
# (the safety-filter results are the headline recipe's policies again, so they are left out of the counts)
$PY -m agents.analysis.failed_scenarios \
  "headline=$r/ppo2rs_pcg_cached_s*_eval-pcg_test.csv" \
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
  "headline, ground truth=$r/ppo2rs_ground_truth_s*_eval-ground_truth_test.csv" \
  "headline, none=$r/ppo2rs_none_s*_eval-none_test.csv" \
  --out $r/failed_scenarios_test.md > /dev/null
echo "wrote $r/failed_scenarios_test.md"

# do the 3-seed PCG recipes (and the headline recipe's other forecasters) differ from the headline
# recipe beyond scenario and seed noise? (paired two-level bootstrap; reporting only)
for suffix in _test _test_offsets; do
  $PY -m agents.analysis.recipe_differences \
    "headline=$r/ppo2rs_pcg_cached_s*_eval-pcg${suffix}.csv" \
    "headline + safety filter=$r/ppo2rs_pcg_cached_s*_eval-pcg-filtered${suffix}.csv" \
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
    "headline, ground truth=$r/ppo2rs_ground_truth_s*_eval-ground_truth${suffix}.csv" \
    "headline, constant velocity=$r/ppo2rs_constant_velocity_s*_eval-constant_velocity${suffix}.csv" \
    "headline, none=$r/ppo2rs_none_s*_eval-none${suffix}.csv" \
    --out $r/recipe_differences${suffix}.md > /dev/null
  echo "wrote $r/recipe_differences${suffix}.md"
  # what the forecasts are worth in the off-path recipe, alone and behind the filter (which checks them)
  p=$r/ppo2path_
  $PY -m agents.analysis.recipe_differences \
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
# (python -m studies.driving.tables README.md docs/driving_study.md copies them in)
$PY -m studies.driving.readme_tables --results $r

# the longer-training runs (10 M and 40 M steps) in one table, and the budget rule applied to them
$PY -m studies.driving.longer_training --out $r/longer_training.md > /dev/null
echo "wrote $r/longer_training.md"

# the validation table of the committed training records, and how validation ranks the recipes
# against test (the older validation_summary.md holds the runs whose directories are gone)
$PY -m agents.analysis.validation_summary --records results/agents/training --out $r/validation_records.md > /dev/null
$PY -m agents.analysis.val_test_agreement --validation $r/validation_summary.md $r/validation_records.md \
  --results $r --out $r/val_test_agreement.md > /dev/null
echo "wrote $r/validation_records.md and $r/val_test_agreement.md"

# the recipes on the validation split (start frames 5, 10, 15 of the 48 validation cars), alone and behind
# the chosen filter setting, against the headline recipe behind it (the runs whose directories exist:
# bash studies/driving/safety_study.sh with VAL_DIR=results/agents/recipe_validation GRID=0.5:0.0 STAGES=validation)
v=$r/safety_validation/ppo2rs_pcg_cached_s; w=$r/recipe_validation/
cell=validation_offsets.csv f=filter-h0.5-m0.0
$PY -m agents.analysis.recipe_differences \
  "headline + safety filter (seeds 3, 4)=${v}*_${f}_${cell}" \
  "headline (seeds 3, 4)=${v}*_nofilter_${cell}" \
  "headline, seed 2 retrained + safety filter=${w}ppo2rs_retrained_pcg_cached_s*_${f}_${cell}" \
  "headline, seed 2 retrained=${w}ppo2rs_retrained_pcg_cached_s*_nofilter_${cell}" \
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

# the validation-only PPO sweep (python -m studies.driving.ppo_sweep run; its records are in results/agents/sweep)
$PY -m studies.driving.ppo_sweep table --records $r/sweep --seeds 0 --out $r/ppo_sweep_validation.md > /dev/null
echo "wrote $r/ppo_sweep_validation.md"
