#!/usr/bin/env bash
# What reactive pedestrians change (docs/driving_study.md, "Pedestrians that react"): every policy under
# the three pedestrian models (config["pedestrians"]: replay, yield, social_force), both protocols (the
# 58 test scenarios, and start offsets 5, 10, 15), into results/agents/pedestrians/, then the tables
# results/agents/pedestrians/pedestrian_tables_test{,_offsets}.md.
#
# Stages (STAGES, default "evaluate runs tables"):
#   evaluate  the bundled policies (agents/policies/*), the human driver, constant speed and the stopped car;
#   runs      the headline recipe's runs found in runs/ (ppo2rs_pcg_cached_s*, and the runs trained among
#             reactive pedestrians, ppo2rsyl_pcg_cached_s* / ppo2rssf_pcg_cached_s*): each tested under
#             every model, with online PCG forecasts (the cross table: trained on X, tested on Y);
#   tables    the markdown tables from the result files (python -m studies.driving.pedestrian_tables);
#   train     trains the headline recipe among yielding and social-force pedestrians, 3 seeds each
#             (about an hour per run on 2 cores at today's speed; not in the default stages).
#
#   bash studies/driving/pedestrians.sh
#   STAGES=train bash studies/driving/pedestrians.sh && STAGES="runs tables" bash studies/driving/pedestrians.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
STAGES=${STAGES:-"evaluate runs tables"}
MODELS=${MODELS:-"replay yield social_force"}
SEEDS=${SEEDS:-"0 1 2"}
out=results/agents/pedestrians

suffix() {  # model -> the result-name suffix agents.evaluate gives it
  [ "$1" = replay ] && echo "" || echo "_peds-$1"
}

for stage in $STAGES; do
  case $stage in
    evaluate)
      for model in $MODELS; do
        for policy in $(ls agents/policies) human constant-speed stopped; do
          $PY -m agents.evaluate --policy "$policy" --pedestrians "$model" --split test --start-offsets 5,10,15 \
            --out-dir $out --no-progress > /dev/null
          echo "evaluated $policy among $model pedestrians"
        done
      done
      ;;
    runs)
      found=0
      for run in $(cd runs 2>/dev/null && ls -d ppo2rs_pcg_cached_s[0-9]* ppo2rsyl_pcg_cached_s[0-9]* \
                   ppo2rssf_pcg_cached_s[0-9]* 2>/dev/null); do
        found=1
        for model in $MODELS; do
          $PY -m agents.evaluate --policy "runs/$run" --pedestrians "$model" --forecaster pcg --split test \
            --start-offsets 5,10,15 --name "${run}_eval-pcg$(suffix "$model")" --out-dir $out --no-progress > /dev/null
          echo "evaluated $run among $model pedestrians"
        done
      done
      [ $found = 1 ] || echo "no headline runs in runs/ (STAGES=train trains the reactive ones; the replay ones come from studies/driving/driving_study.sh)"
      ;;
    train)
      for seed in $SEEDS; do
        $PY -m agents.train --recipe headline-yield --run-dir runs/ppo2rsyl_pcg_cached_s$seed --seed "$seed"
        $PY -m agents.train --recipe headline-social-force --run-dir runs/ppo2rssf_pcg_cached_s$seed --seed "$seed"
      done
      ;;
    tables)
      for protocol in test test_offsets; do
        $PY -m studies.driving.pedestrian_tables --results $out --protocol $protocol \
          --out $out/pedestrian_tables_$protocol.md > /dev/null
        echo "wrote $out/pedestrian_tables_$protocol.md"
      done
      ;;
    *) echo "unknown stage $stage (evaluate, runs, tables, train)" >&2; exit 2 ;;
  esac
done
