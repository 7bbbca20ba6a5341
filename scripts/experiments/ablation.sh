#!/usr/bin/env bash
# One setting of an ablation (docs/RESULTS.md, "Reproducing the paper's gridworld figures"):
# trains SCENARIO in MODE for every seed through `pegmarl train`, with the preset changed by
# `--set KEY=VALUE` flags, into OUT_DIR/SCENARIO/VARIANT/seedN (resumable, see train_run.sh).
# Plot a family of settings with `pegmarl plot OUT_DIR/SCENARIO/*/seed* --group-by dir` (or
# `--group-by mode-eta` for an η sweep) and summarise with summarize.py OUT_DIR.
#
# STOP_MARGIN=N (env): stop each run N env steps after it met the bar (train_run.sh, stop_at_bar.py).
#
# Usage: scripts/experiments/ablation.sh OUT_DIR SCENARIO MODE VARIANT "SEEDS" STEPS DEMOS [KEY=VALUE...]
#   DEMOS: a demonstration directory, "" for the scenario's BFS sets, or a template naming
#   {seed} (the run's seed), e.g. 'runs/demos/door-hard-ckpt-s{seed}' (one set per seed).
#   e.g. scripts/experiments/ablation.sh runs/eta door-hard pegmarl pegmarl-eta0.02 "1 2 3" \
#            10000000 'runs/demos/door-hard-ckpt-s{seed}' discriminator.eta=0.02
set -euo pipefail
out=${1:?usage: ablation.sh OUT_DIR SCENARIO MODE VARIANT SEEDS STEPS DEMOS [KEY=VALUE...]}
scenario=${2:?}
mode=${3:?}
variant=${4:?}
seeds=${5:?}
steps=${6:?}
demos=${7?}
shift 7
flags=()
for kv in "$@"; do flags+=(--set "$kv"); done
here=$(dirname "$0")
for seed in $seeds; do
    VARIANT="$variant" "$here/train_run.sh" "$out" "$scenario" "$mode" "$seed" "$steps" 2 \
        "${demos//\{seed\}/$seed}" "${flags[@]}"
done
