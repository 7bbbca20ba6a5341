#!/usr/bin/env bash
# Starts the discriminator service, the learner and N actors as separate processes from a
# preset config (lava-2, pegmarl), waits for the learner, then stops the rest.
# Usage: [PEGMARL=path/to/pegmarl] deploy/local/launch.sh RUN_DIR [ACTORS] [STEPS]
#   ACTORS  actor processes (default 2; the config's actors.count is set to it)
#   STEPS   total env steps (default 200000)
#   PEGMARL (environment) the pegmarl executable (default: `pegmarl` on PATH)
# Exits 0 once the learner finished and every process it started is gone.
set -euo pipefail
run_dir=${1:?usage: launch.sh RUN_DIR [ACTORS] [STEPS]}
actors=${2:-2}
steps=${3:-200000}
pegmarl=${PEGMARL:-pegmarl}
command -v "$pegmarl" > /dev/null || {
    echo "launch.sh: no executable \`$pegmarl\`: put pegmarl on PATH (README, quick start) or set PEGMARL=path/to/pegmarl" >&2
    exit 1
}
mkdir -p "$run_dir/logs"
config="$run_dir/run.toml"
"$pegmarl" config preset --scenario lava-2 --mode pegmarl > "$config"
# Adjust the preset: actor count, budget, and a run id of its own so runs never share memory.
sed -i -e "s/^total_env_steps = .*/total_env_steps = $steps/" \
       -e "s/^count = .*/count = $actors/" \
       -e "s/^run_id = .*/run_id = \"launch-$$\"/" "$config"
"$pegmarl" config check "$config" > /dev/null

pids=()
cleanup() { for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done; wait || true; }
trap cleanup EXIT INT TERM

# The service prints its bound address on stdout once listening.
# `exec`, so that DISC_PID is the service itself: a signal to the coproc's bash would not reach it,
# and the clean-up's `wait` would never return.
coproc DISC { exec "$pegmarl" discriminator --config "$config" --bfs-demos lava-2 --bind 127.0.0.1:0 \
    --print-addr --checkpoint-dir "$run_dir/checkpoints/discriminator" 2> "$run_dir/logs/discriminator.log"; }
pids+=("$DISC_PID")
read -r addr <&"${DISC[0]}"
echo "discriminator listening on $addr"

"$pegmarl" learner --config "$config" --run-dir "$run_dir" --discriminator "http://$addr" \
    2> "$run_dir/logs/learner.log" &
learner=$!
for ((i = 0; i < actors; i++)); do
    "$pegmarl" actor --config "$config" --actor-id "$i" 2> "$run_dir/logs/actor-$i.log" &
    pids+=("$!")
done
wait "$learner"
echo "learner finished: $run_dir/metrics.csv"
