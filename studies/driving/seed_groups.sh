# Sourced by driving_study.sh and driving_tables.sh: the (training, test) forecaster pairs of the
# driving tables and the `agents.evaluate --seeds` groups built from a study's result files.
# PCG runs train with pcg_cached and are tested with both the online pcg and pcg_cached, and with the
# online pcg behind the forecast safety filter (pcg-filtered: studies/driving/safety_study.sh); runs of the other
# forecasters are tested with their own, alone and behind the filter (<fc>-filtered).
FORECASTER_PAIRS="pcg_cached:pcg pcg_cached:pcg_cached pcg_cached:pcg-filtered none:none none:none-filtered constant_velocity:constant_velocity constant_velocity:constant_velocity-filtered ground_truth:ground_truth ground_truth:ground_truth-filtered"

# seed_groups PREFIX SUFFIX LABEL: append "LABEL trained with X, tested with Y=file,file,..." to the
# array `groups` for every pair with result files results/agents/PREFIX<X>_s<seed>_eval-<Y>SUFFIX.json
seed_groups() {
  local prefix=$1 suffix=$2 label=$3 pair fc eval_fc files
  for pair in $FORECASTER_PAIRS; do
    fc=${pair%%:*}; eval_fc=${pair##*:}
    # seeds only: not <run>_rerun (a job run again, listed by studies.driving.longer_training, never pooled)
    files=$(ls results/agents/${prefix}${fc}_s[0-9]*_eval-${eval_fc}${suffix}.json 2>/dev/null \
              | grep -E "/${prefix}${fc}_s[0-9]+_eval-" | paste -sd, - || true)
    if [ -n "$files" ]; then groups+=("${label}trained with ${fc}, tested with ${eval_fc/-filtered/ behind the safety filter}=$files"); fi
  done
}
