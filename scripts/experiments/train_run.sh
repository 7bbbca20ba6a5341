#!/usr/bin/env bash
# One learning run of the sweeps (learning.sh, suboptimal.sh, paper.sh): skips a run that
# finished with the same step budget, starts an unfinished, interrupted or differently budgeted
# one over (its metrics would be appended to), trains it through `pegmarl train`, and reports a
# failure without stopping the sweep (exit 0 either way).
#
# Usage: train_run.sh OUT_DIR SCENARIO MODE SEED STEPS ACTORS [DEMOS_DIR [TRAIN_FLAG...]]
#   DEMOS_DIR may be "" (the scenario's default demonstrations); TRAIN_FLAGs go to
#   `pegmarl train` as they are (e.g. --config my.toml). The run directory is
#   OUT_DIR/SCENARIO/MODE/seedSEED, or OUT_DIR/SCENARIO/$VARIANT/seedSEED when VARIANT is set
#   (ablation.sh: one directory per setting). With STOP_MARGIN=N set, stop_at_bar.py stops the
#   run N env steps after it meets the bar of summarize.py (a run that never does trains its
#   whole budget); such a run counts as done.
set -euo pipefail
out=${1:?usage: train_run.sh OUT_DIR SCENARIO MODE SEED STEPS ACTORS [DEMOS_DIR [TRAIN_FLAG...]]}
scenario=${2:?}
mode=${3:?}
seed=${4:?}
steps=${5:?}
actors=${6:?}
demos=${7:-}
shift $(($# < 7 ? $# : 7))
pegmarl=${PEGMARL:-target/release/pegmarl}
export RUST_BACKTRACE=0
dir="$out/$scenario/${VARIANT:-$mode}/seed$seed"
if { "$(dirname "$0")/run_finished.py" "$dir" || [ -f "$dir/stopped_at_bar.json" ]; } &&
    grep -qsx "total_env_steps = $steps" "$dir/config.toml"; then
    echo "done already: $dir"
    exit 0
fi
echo "training $scenario $mode seed $seed -> $dir"
rm -rf "$dir"
mkdir -p "$(dirname "$dir")"
extra=()
[ -n "$demos" ] && extra=(--demos "$demos")
"$pegmarl" train --scenario "$scenario" --mode "$mode" --seed "$seed" --steps "$steps" \
    --actors "$actors" "${extra[@]}" "$@" --run-dir "$dir" --no-progress > "$dir.out" 2> "$dir.err" &
train=$!
[ -n "${STOP_MARGIN:-}" ] && "$(dirname "$0")/stop_at_bar.py" "$dir" "$scenario" "$STOP_MARGIN" "$train" &
if ! wait "$train" && [ ! -f "$dir/stopped_at_bar.json" ]; then
    echo "failed: $dir (see $dir.err)" >&2
fi
wait
