#!/usr/bin/env bash
# Mean ± std learning curves (return and success) across the seeds of every mode of one scenario
# of a sweep (its finished runs): OUT_DIR/SCENARIO-return.png and OUT_DIR/SCENARIO-success.png.
#
# Usage: plot_scenario.sh OUT_DIR SCENARIO [TITLE_PREFIX [LABEL_SUFFIX]]
#   LABEL_SUFFIX is appended to the legend label of every mode that learns from demonstrations
#   (`*` marks suboptimal demonstrations; mappo stays unmarked).
set -euo pipefail
out=${1:?usage: plot_scenario.sh OUT_DIR SCENARIO [TITLE_PREFIX [LABEL_SUFFIX]]}
scenario=${2:?}
title=${3:-$scenario}
suffix=${4:-}
pegmarl=${PEGMARL:-target/release/pegmarl}
# Finished runs only: a failed run has no metrics, and a running one would cut every curve of
# its mode to its length (curves are averaged over the common prefix).
runs=()
for dir in "$out/$scenario"/*/seed*/; do
    "$(dirname "$0")/run_finished.py" "$dir" && runs+=("$dir")
done
[ ${#runs[@]} -gt 0 ] || { echo "no finished run under $out/$scenario" >&2; exit 1; }
"$pegmarl" plot "${runs[@]}" --metric mean_return --out "$out/$scenario-return.png" \
    --title "$title: mean return" --label-suffix "$suffix"
"$pegmarl" plot "${runs[@]}" --metric success_rate --out "$out/$scenario-success.png" \
    --title "$title: success rate" --label-suffix "$suffix"
