#!/usr/bin/env bash
# The paper's joint-demonstration experiment (Figure 6) on the SMAX combat maps, through the real
# system (`pegmarl train`: discriminator service + learner + actors as processes):
#   1. source runs: mappo (DM2's IPPO baseline settings, the combat preset) on each map, seeds
#      1..N for a map of N allies, keeping every checkpoint (checkpoint_history = true);
#   2. joint sets (`demos collect --source joint`, 1,000 episodes as in DM2): co-trained — the
#      policies of source seed 1 at its kept checkpoint closest to the target win rate (the
#      paper's demonstrations had ≈ 30 %); non-co-trained ("diff") — agent i's policy from source
#      seed i, each run at its own checkpoint closest to the target, executed together;
#   3. {pegmarl, dm2} × {co-trained, non-co-trained} × seeds, trained on those sets;
#   4. win-rate and return curves per map (mean ± std across seeds): the "-diff" curves are the
#      non-co-trained sets, as in the paper's legend; summary.md with the final win rates.
#
# Usage: scripts/experiments/joint.sh OUT_DIR [OPTIONS] [-- TRAIN_FLAG...]
#   --maps "M..."           default "5m_vs_6m 3s_vs_4z"                (env MAPS)
#   --modes "M..."          default "pegmarl dm2"                      (env MODES)
#   --seeds "N..."          default "1 2 3"                            (env SEEDS)
#   --steps N               budget of every pegmarl/dm2 run, default 10000000 (env STEPS)
#   --source-steps N        budget of every source run, default 5000000 (env SOURCE_STEPS)
#   --target-win-rate R     default 0.3                                (env TARGET_WIN_RATE)
#   --episodes N            episodes per joint set, default 1000       (env EPISODES)
#   --actors N              actor processes per run, default 2         (env ACTORS)
#   TRAIN_FLAGs go to every pegmarl/dm2 `pegmarl train`, e.g. -- --set discriminator.epochs=10
# Resumable: finished runs (same budget) and collected sets are kept (train_run.sh).
# Layout: OUT_DIR/source/smax-<map>/mappo/seed<N>/, OUT_DIR/demos/smax-<map>-{co,diff}/,
# OUT_DIR/runs/smax-<map>/{pegmarl,pegmarl-diff,dm2,dm2-diff}/seed<N>/,
# OUT_DIR/runs/smax-<map>-{win,return}.png, OUT_DIR/summary.md.
# Needs `cargo build --release -p pegmarl` (or PEGMARL=path/to/pegmarl).
#   e.g. a tiny end-to-end check (one 51,200-step iteration per run, about 3 minutes, nothing
#   learned):
#   scripts/experiments/joint.sh runs/joint-check --maps 3s_vs_4z --seeds 1 --steps 51200 \
#       --source-steps 51200 --episodes 20
set -euo pipefail
usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
out=${1:-}
[ -z "$out" ] || [ "${out#-}" != "$out" ] && usage
shift
maps=${MAPS:-5m_vs_6m 3s_vs_4z}
modes=${MODES:-pegmarl dm2}
seeds=${SEEDS:-1 2 3}
steps=${STEPS:-10000000}
source_steps=${SOURCE_STEPS:-5000000}
target=${TARGET_WIN_RATE:-0.3}
episodes=${EPISODES:-1000}
actors=${ACTORS:-2}
while [ $# -gt 0 ]; do
    case "$1" in
        --maps) maps=${2:?}; shift 2 ;;
        --modes) modes=${2:?}; shift 2 ;;
        --seeds) seeds=${2:?}; shift 2 ;;
        --steps) steps=${2:?}; shift 2 ;;
        --source-steps) source_steps=${2:?}; shift 2 ;;
        --target-win-rate) target=${2:?}; shift 2 ;;
        --episodes) episodes=${2:?}; shift 2 ;;
        --actors) actors=${2:?}; shift 2 ;;
        --) shift; break ;;
        *) echo "unknown option: $1" >&2; usage ;;
    esac
done
train_flags=("$@")
pegmarl=${PEGMARL:-target/release/pegmarl}
export PEGMARL="$pegmarl"
export RUST_BACKTRACE=0
here=$(dirname "$0")
[ -x "$pegmarl" ] || { echo "no pegmarl executable at $pegmarl (cargo build --release -p pegmarl, or set PEGMARL)" >&2; exit 1; }
for mode in $modes; do
    case "$mode" in pegmarl | dm2) ;; *) echo "unknown mode: $mode (pegmarl or dm2)" >&2; exit 2 ;; esac
done

allies() { # the ally count of a map: the number before its first unit letter
    local n=${1%%[a-z]*}
    case "$n" in '' | *[!0-9]*) echo "cannot read the ally count of map $1" >&2; exit 2 ;; esac
    echo "$n"
}

collect() { # SCENARIO KIND POLICY_DIRS: one joint set, unless it is there already
    local dir="$out/demos/$1-$2"
    [ -f "$dir/manifest.json" ] && return 0
    echo "collecting $dir"
    rm -rf "$dir"
    mkdir -p "$out/demos"
    "$pegmarl" demos collect --scenario "$1" --source joint --policy "$3" \
        --target-win-rate "$target" --episodes "$episodes" --out "$dir" > "$dir.out" 2> "$dir.log" ||
        { echo "failed: $dir (see $dir.log)" >&2; exit 1; }
}

for map in $maps; do
    scenario="smax-$map"
    n=$(allies "$map")
    # 1. Source runs, one per ally (non-co-trained sets take agent i from run i).
    sources=()
    for s in $(seq 1 "$n"); do
        "$here/train_run.sh" "$out/source" "$scenario" mappo "$s" "$source_steps" "$actors" "" \
            --set checkpoint_history=true
        sources+=("$out/source/$scenario/mappo/seed$s")
    done
    # 2. The two joint sets.
    collect "$scenario" co "${sources[0]}"
    collect "$scenario" diff "$(IFS=,; echo "${sources[*]}")"
    # 3. The runs, seed-major so that an interrupted grid still has balanced seeds.
    for seed in $seeds; do
        for mode in $modes; do
            VARIANT=$mode "$here/train_run.sh" "$out/runs" "$scenario" "$mode" "$seed" "$steps" \
                "$actors" "$out/demos/$scenario-co" "${train_flags[@]}"
            VARIANT=$mode-diff "$here/train_run.sh" "$out/runs" "$scenario" "$mode" "$seed" "$steps" \
                "$actors" "$out/demos/$scenario-diff" "${train_flags[@]}"
        done
    done
    # 4. Curves by directory: pegmarl, pegmarl-diff, dm2, dm2-diff.
    runs=()
    for dir in "$out/runs/$scenario"/*/seed*/; do
        "$here/run_finished.py" "$dir" && runs+=("$dir")
    done
    if [ ${#runs[@]} -gt 0 ]; then
        "$pegmarl" plot "${runs[@]}" --group-by dir --metric success_rate \
            --out "$out/runs/$scenario-win.png" --title "$scenario: win rate (joint demonstrations)"
        "$pegmarl" plot "${runs[@]}" --group-by dir --metric mean_return \
            --out "$out/runs/$scenario-return.png" --title "$scenario: mean return (joint demonstrations)"
    fi
done
"$here/summarize.py" --success 0.9 "$out/runs" > "$out/summary.md"
cat "$out/summary.md"
