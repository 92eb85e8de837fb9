#!/usr/bin/env bash
# The README's driving tables: mean ± std over training seeds of every study run's test results,
# one row per (recipe, training forecaster, test forecaster), for both protocols:
# results/agents/driving_tables_test.md (58 scenarios) and driving_tables_test_offsets.md (174).
# Reads the result files that scripts/driving_study.sh writes; trains nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
r=results/agents
# recipe prefix | label
recipes=(
  "ppo2cpa_|closest-approach columns"
  "ppo2cpa_nofcpen_|closest-approach columns, no forecast-collision reward"
  "ppo2_|no closest-approach columns"
  "ppo3m_|no closest-approach columns, 3 M steps"
)
source scripts/seed_groups.sh
for suffix in _test _test_offsets; do
  groups=()
  for entry in "${recipes[@]}"; do
    seed_groups "${entry%%|*}" "$suffix" "${entry#*|}: "
  done
  $PY -m agents.evaluate --seeds "${groups[@]}" --out $r/driving_tables${suffix}.md > /dev/null
  echo "wrote $r/driving_tables${suffix}.md"
done
