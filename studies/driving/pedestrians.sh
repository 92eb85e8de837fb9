#!/usr/bin/env bash
# What reactive pedestrians change (docs/driving_study.md, "Pedestrians that react"): every policy under
# the three pedestrian models (config["pedestrians"]: replay, yield, social_force), both protocols (the
# 58 test scenarios, and start offsets 5, 10, 15), into results/agents/pedestrians/, then the tables
# results/agents/pedestrians/pedestrian_tables_test{,_offsets}.md.
#
# Stages (STAGES, default "evaluate runs tables"):
#   evaluate  the bundled policies (agents/policies/*), the human driver, constant speed and the stopped car;
#   runs      the runs of studies/driving/reactive_1500k.json found in runs/ (the headline recipe's settings at
#             1.5 M steps among replayed, yielding and social-force pedestrians: ppo1500k_{rp,yl,sf}_pcg_cached_s*),
#             each finished one tested under every model with online PCG forecasts (the cross table: trained
#             on X, tested on Y) and with its training forecaster pcg_cached (a diagnostic); and the
#             headline recipe's 10 M-step runs (ppo10m_pcg_cached_s*, trained among replayed pedestrians)
#             under every model; a result file already written is kept (RUNS="name ..." picks runs);
#   tables    the markdown tables from the result files (python -m studies.driving.pedestrian_tables);
#   train     the nine runs of studies/driving/reactive_1500k.json (sharedspace jobs run, two at a time on
#             two cores, resumable; about 3 hours of CPU in all; not in the default stages).
#
#   bash studies/driving/pedestrians.sh
#   STAGES=train bash studies/driving/pedestrians.sh && STAGES="runs tables" bash studies/driving/pedestrians.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-python}
STAGES=${STAGES:-"evaluate runs tables"}
MODELS=${MODELS:-"replay yield social_force"}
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
      for run in ${RUNS:-$(cd runs 2>/dev/null && ls -d ppo1500k_rp_pcg_cached_s[0-9]* ppo1500k_yl_pcg_cached_s[0-9]* \
                   ppo1500k_sf_pcg_cached_s[0-9]* ppo10m_pcg_cached_s[0-9]* 2>/dev/null)}; do
        [ -d "runs/$run/final" ] || { echo "$run: not finished, skipped"; continue; }
        found=1
        fcs="pcg pcg_cached"  # the online model the runs are tested with, and their training forecaster
        [[ $run == ppo10m_* ]] && fcs=pcg  # the headline recipe's 10 M-step runs: as the driving tables test them
        for model in $MODELS; do
          for fc in $fcs; do
            name="${run}_eval-$fc$(suffix "$model")"
            [ -f "$out/${name}_test_offsets.json" ] && continue
            if [ $fc = pcg ]; then how=(--forecaster pcg); else how=(--env-config '{"forecaster": "pcg_cached"}'); fi
            $PY -m agents.evaluate --policy "runs/$run" --pedestrians "$model" "${how[@]}" --split test --batched \
              --start-offsets 5,10,15 --name "$name" --out-dir $out --no-progress > /dev/null
            echo "evaluated $run among $model pedestrians with $fc forecasts"
          done
        done
      done
      [ $found = 1 ] || echo "no finished runs of studies/driving/reactive_1500k.json in runs/ (STAGES=train trains them)"
      ;;
    train)
      ${SHAREDSPACE:-sharedspace} jobs run studies/driving/reactive_1500k.json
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
