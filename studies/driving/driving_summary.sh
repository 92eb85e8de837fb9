#!/usr/bin/env bash
# results/agents/SUMMARY.md: every driving result file beside the published T-IV 2024 table
# (baselines, bundled policies, then every study run; the 58-scenario protocol first, then the
# start-offset protocol). Rerun after any evaluation; it only reads result files.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
r=results/agents
files=()
for suffix in _test _test_offsets; do
  for f in $r/human$suffix.json $r/constant-speed$suffix.json $r/stopped$suffix.json \
           $r/ppo_paper_pcg$suffix.json $r/ppo_paper_cv$suffix.json $r/ppo_paper_cv_eval-*$suffix.json \
           $r/ppo[0-9]*_s[0-9]*$suffix.json $r/constant-speed-highway$suffix.json $r/ppo_highway_cv$suffix.json; do
    [ -f "$f" ] && files+=("$f")
  done
done
$PY -m agents.evaluate --summarize "${files[@]}" --out $r/SUMMARY.md
