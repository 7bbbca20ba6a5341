#!/usr/bin/env bash
# Mean ± std learning curves (return and success) across the seeds of every mode of one scenario
# of a sweep: OUT_DIR/SCENARIO-return.png and OUT_DIR/SCENARIO-success.png.
#
# Usage: plot_scenario.sh OUT_DIR SCENARIO [TITLE_PREFIX]
set -euo pipefail
out=${1:?usage: plot_scenario.sh OUT_DIR SCENARIO [TITLE_PREFIX]}
scenario=${2:?}
title=${3:-$scenario}
pegmarl=${PEGMARL:-target/release/pegmarl}
"$pegmarl" plot "$out/$scenario"/*/seed*/ --metric mean_return --out "$out/$scenario-return.png" \
    --title "$title: mean return"
"$pegmarl" plot "$out/$scenario"/*/seed*/ --metric success_rate --out "$out/$scenario-success.png" \
    --title "$title: success rate"
