#!/usr/bin/env bash
# The paper's gridworld grid through the real system (`pegmarl train`: discriminator service +
# learner + actors as processes): scenarios × modes × demonstration qualities × seeds, then one
# summary table (summarize.py) and one figure per scenario and quality with every mode (mean ± std
# across seeds; suboptimal runs marked `*` in the legends, as in the paper).
#
# Usage: scripts/experiments/paper.sh OUT_DIR [OPTIONS] [-- TRAIN_FLAG...]
#   --scenarios "S..."     default "lava-2 lava-3 lava-4 door-easy door-hard"   (env SCENARIOS)
#   --modes "M..."         default "pegmarl dm2 magail mappo"                   (env MODES)
#   --qualities "Q..."     default "optimal suboptimal"                         (env QUALITIES)
#   --seeds "N..."         default "1 2 3 4 5"                                  (env SEEDS)
#   --steps N              every scenario's budget (default lava 5M, door 10M)  (env STEPS)
#   --actors N             actor processes per run, default 2                   (env ACTORS)
#   --optimal-demos T      optimal set directory template; default "" = the BFS-expert sets
#                          `pegmarl train` generates (20 episodes per agent)  (env OPTIMAL_DEMOS)
#   --suboptimal-demos T   suboptimal set directory template; default
#                          OUT_DIR/demos/{scenario}-ckpt-s1, collected when missing with
#                          `pegmarl demos collect --source ppo --quality suboptimal` (the
#                          checkpoint method; 20 episodes per agent for lava, 10 for door, seed
#                          DEMO_SEED = 1)                                    (env SUBOPTIMAL_DEMOS)
#   TRAIN_FLAGs go to every `pegmarl train`, e.g. -- --set discriminator.eta=0.02
# A template may name {scenario} and {seed} (the run's seed), e.g.
#   --suboptimal-demos 'runs/demos/{scenario}-ckpt-s{seed}'.
#
# Resumable: a run that finished with the same budget is skipped, any other one (interrupted,
# unfinished, other budget) is started over (train_run.sh). mappo ignores demonstrations: its
# runs are made once, under OUT_DIR/optimal/, and linked into OUT_DIR/suboptimal/.
# Layout: OUT_DIR/<quality>/<scenario>/<mode>/seed<N>/ (run directories),
# OUT_DIR/<quality>/<scenario>-{return,success}.png, OUT_DIR/summary.md.
# STOP_MARGIN=N (env) stops each run N env steps after it met the bar (stop_at_bar.py); runs that
# never meet it train their whole budget. docs/RESULTS.md's gridworld runs used 1000000 (door)
# and 500000 (lava).
# Needs `cargo build --release -p pegmarl` (or PEGMARL=path/to/pegmarl).
#   e.g. a tiny end-to-end check:
#   scripts/experiments/paper.sh runs/paper-check --scenarios "lava-2 door-easy" \
#       --modes "pegmarl mappo" --seeds 1 --steps 100000
set -euo pipefail
usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
out=${1:-}
[ -z "$out" ] || [ "${out#-}" != "$out" ] && usage
shift
scenarios=${SCENARIOS:-lava-2 lava-3 lava-4 door-easy door-hard}
modes=${MODES:-pegmarl dm2 magail mappo}
qualities=${QUALITIES:-optimal suboptimal}
seeds=${SEEDS:-1 2 3 4 5}
steps=${STEPS:-}
actors=${ACTORS:-2}
optimal_demos=${OPTIMAL_DEMOS:-}
default_suboptimal="$out/demos/{scenario}-ckpt-s${DEMO_SEED:-1}"
suboptimal_demos=${SUBOPTIMAL_DEMOS:-$default_suboptimal}
while [ $# -gt 0 ]; do
    case "$1" in
        --scenarios) scenarios=${2:?}; shift 2 ;;
        --modes) modes=${2:?}; shift 2 ;;
        --qualities) qualities=${2:?}; shift 2 ;;
        --seeds) seeds=${2:?}; shift 2 ;;
        --steps) steps=${2:?}; shift 2 ;;
        --actors) actors=${2:?}; shift 2 ;;
        --optimal-demos) optimal_demos=${2?}; shift 2 ;;
        --suboptimal-demos) suboptimal_demos=${2:?}; shift 2 ;;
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
for q in $qualities; do
    case "$q" in optimal | suboptimal) ;; *) echo "unknown quality: $q" >&2; exit 2 ;; esac
done

budget() { # the step budget of a scenario
    if [ -n "$steps" ]; then echo "$steps"
    elif [ "${1#lava}" != "$1" ]; then echo 5000000
    else echo 10000000; fi
}
demo_episodes() { # Table 5 set sizes: 20 episodes per agent for lava, 10 for door
    if [ "${1#lava}" != "$1" ]; then echo 20; else echo 10; fi
}
demos_dir() { # QUALITY SCENARIO SEED: the set directory of a run ("" = generated BFS sets)
    local template=$optimal_demos
    [ "$1" = suboptimal ] && template=$suboptimal_demos
    template=${template//\{scenario\}/$2}
    echo "${template//\{seed\}/$3}"
}

# 1. Suboptimal sets of the default location that are missing.
if [[ " $qualities " == *" suboptimal "* ]] && [ "$suboptimal_demos" = "$default_suboptimal" ]; then
    mkdir -p "$out/demos"
    for scenario in $scenarios; do
        dir=$(demos_dir suboptimal "$scenario" 1)
        [ -f "$dir/manifest.json" ] && continue
        echo "collecting $dir"
        rm -rf "$dir"
        "$pegmarl" demos collect --scenario "$scenario" --source ppo --quality suboptimal \
            --method checkpoint --episodes "$(demo_episodes "$scenario")" --seed "${DEMO_SEED:-1}" \
            --out "$dir" > "$dir.out" 2> "$dir.log" ||
            { echo "failed: $dir (see $dir.log)" >&2; exit 1; }
    done
fi

# 2. The runs, seed-major so that an interrupted grid still has balanced seeds.
for seed in $seeds; do
    for q in $qualities; do
        for scenario in $scenarios; do
            for mode in $modes; do
                if [ "$mode" = mappo ]; then
                    "$here/train_run.sh" "$out/optimal" "$scenario" mappo "$seed" \
                        "$(budget "$scenario")" "$actors" "" "${train_flags[@]}"
                    if [ "$q" = suboptimal ]; then
                        mkdir -p "$out/suboptimal/$scenario"
                        ln -sfn "../../optimal/$scenario/mappo" "$out/suboptimal/$scenario/mappo"
                    fi
                    continue
                fi
                demos=$(demos_dir "$q" "$scenario" "$seed")
                if [ -n "$demos" ] && [ ! -f "$demos/manifest.json" ]; then
                    echo "failed: $q/$scenario/$mode/seed$seed: no demonstration set $demos" >&2
                    continue
                fi
                "$here/train_run.sh" "$out/$q" "$scenario" "$mode" "$seed" \
                    "$(budget "$scenario")" "$actors" "$demos" "${train_flags[@]}"
            done
        done
    done
done

# 3. One figure per scenario and quality, then the summary table.
for q in $qualities; do
    suffix=""
    [ "$q" = suboptimal ] && suffix="*"
    for scenario in $scenarios; do
        [ -d "$out/$q/$scenario" ] || continue
        "$here/plot_scenario.sh" "$out/$q" "$scenario" "$scenario, $q demonstrations" "$suffix" > /dev/null ||
            echo "failed: plots of $q/$scenario" >&2
    done
done
roots=()
for q in $qualities; do [ -d "$out/$q" ] && roots+=("$out/$q"); done
"$here/summarize.py" --window 10 "${roots[@]}" | tee "$out/summary.md"
