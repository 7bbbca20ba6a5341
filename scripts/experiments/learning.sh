#!/usr/bin/env bash
# Learning runs for docs/RESULTS.md: every (scenario, mode, seed) through the real system
# (`pegmarl train`: discriminator service + learner + actors as processes), then one plot per
# scenario with mean ± std across seeds.
#
# Usage: scripts/experiments/learning.sh OUT_DIR "SCENARIOS" "MODES" "SEEDS" [STEPS] [ACTORS] [DEMOS_DIR]
#   e.g. scripts/experiments/learning.sh runs/results "lava-2 door-easy" "pegmarl mappo" "1 2 3 4 5" 2000000 2
# DEMOS_DIR (one scenario's demonstration set) goes to every mode that uses demonstrations;
# without it they use the scenario's default (BFS experts for the gridworlds).
set -euo pipefail
out=${1:?usage: learning.sh OUT_DIR SCENARIOS MODES SEEDS [STEPS] [ACTORS] [DEMOS_DIR]}
scenarios=${2:?}
modes=${3:?}
seeds=${4:?}
steps=${5:-2000000}
actors=${6:-2}
demos=${7:-}
pegmarl=${PEGMARL:-target/release/pegmarl}
export PEGMARL="$pegmarl"
here=$(dirname "$0")
mkdir -p "$out"
for scenario in $scenarios; do
    for mode in $modes; do
        for seed in $seeds; do
            if [ "$mode" = mappo ]; then
                "$here/train_run.sh" "$out" "$scenario" "$mode" "$seed" "$steps" "$actors"
            else
                "$here/train_run.sh" "$out" "$scenario" "$mode" "$seed" "$steps" "$actors" ${demos:+"$demos"}
            fi
        done
    done
    "$here/plot_scenario.sh" "$out" "$scenario"
done
