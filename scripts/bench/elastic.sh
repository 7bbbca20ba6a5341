#!/usr/bin/env bash
# Elastic actors with a fixed batch (docs/BENCHMARKS.md, "Elastic actors"): one lava-4 pegmarl
# run started by hand (discriminator service, learner, actors) that goes 1 -> 4 -> 2 actors.
# Actor 0 runs alone for PHASE_S seconds, actors 1-3 join for PHASE_S, actors 2 and 3 are stopped
# (SIGINT, as Ctrl-C does; KILL=1 kills them with SIGKILL instead) and the two left run for
# PHASE_S; then the learner is stopped. The run's metrics.csv
# then says, per phase (iterations whose chunks came from exactly those actors), how many
# iterations ran, the steps in each batch (batch_steps: always ppo.buffer_steps = 4096) and the
# env steps per second; iterations with chunks of another mix of actors are the transitions.
# Usage: [PEGMARL=path/to/pegmarl] [KILL=1] scripts/bench/elastic.sh OUT_DIR [PHASE_S]
set -euo pipefail
out=${1:?usage: elastic.sh OUT_DIR [PHASE_S]}
phase_s=${2:-20}
pegmarl=${PEGMARL:-pegmarl}
command -v "$pegmarl" > /dev/null || {
    echo "elastic.sh: no executable \`$pegmarl\`: set PEGMARL=path/to/pegmarl" >&2
    exit 1
}
mkdir -p "$out/logs"
config="$out/run.toml"
# The batch is 4 chunks (of 16 envs x 64 steps); ids 0..4 may be connected; one is launched.
"$pegmarl" config preset --scenario lava-4 --mode pegmarl > "$config"
sed -i -e "s/^total_env_steps = .*/total_env_steps = 100000000/" \
       -e "s/^count = 2$/count = 1/" \
       -e "s/^max = 0$/max = 4/" \
       -e "s/^chunks_per_iteration = 0$/chunks_per_iteration = 4/" \
       -e "s/^run_id = .*/run_id = \"elastic-$$\"/" "$config"
"$pegmarl" config check "$config" > /dev/null

pids=()
cleanup() { for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done; wait || true; }
trap cleanup EXIT INT TERM

coproc DISC { exec "$pegmarl" discriminator --config "$config" --bfs-demos lava-4 --bind 127.0.0.1:0 \
    --print-addr 2> "$out/logs/discriminator.log"; }
pids+=("$DISC_PID")
read -r addr <&"${DISC[0]}"

"$pegmarl" learner --config "$config" --run-dir "$out/run" --discriminator "http://$addr" \
    2> "$out/logs/learner.log" &
learner=$!
actor() {
    "$pegmarl" actor --config "$config" --actor-id "$1" 2> "$out/logs/actor-$1.log" &
    actor_pid[$1]=$!
    pids+=("$!")
}
declare -A actor_pid
actor 0
sleep "$phase_s"
echo "4 actors" >&2
actor 1; actor 2; actor 3
sleep "$phase_s"
signal=INT
[[ "${KILL:-0}" == 1 ]] && signal=KILL
echo "2 actors (2 and 3 stopped with SIG$signal)" >&2
kill "-$signal" "${actor_pid[2]}" "${actor_pid[3]}"
sleep "$phase_s"
kill -INT "$learner"
wait "$learner"

python3 - "$out/run/metrics.csv" <<'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
# The phases in order, by the set of actors whose chunks an iteration trained on; an iteration
# of any other set (actors joining), and the first of each new set (its wait includes the
# change: the joins, or the timeout after the kill), is a transition, and so is the run's first
# (it includes the start of the processes).
phases = [("1 actor", {"0"}), ("4 actors", {"0", "1", "2", "3"}), ("2 actors", {"0", "1"})]
transitions = ["1 -> 4", "4 -> 2", "after"]
stats = {}
k, prev_wall = 0, 0.0
for i, r in enumerate(rows):
    wall = float(r["wall_s"])
    ids = set(r["actor_ids"].split())
    if i == 0:
        name = "start"
    elif ids == phases[k][1]:
        name = phases[k][0]
    elif k + 1 < len(phases) and ids == phases[k + 1][1]:
        # The first iteration of the next set: its wait includes the change (joins, or the
        # timeout after the kill).
        name = transitions[k]
        k += 1
    else:
        name = transitions[k]
    s = stats.setdefault(name, {"iterations": 0, "steps": 0, "seconds": 0.0, "batch": set()})
    s["iterations"] += 1
    s["steps"] += int(r["batch_steps"])
    s["seconds"] += wall - prev_wall
    s["batch"].add(int(r["batch_steps"]))
    prev_wall = wall
print("| phase | iterations | batch_steps | seconds | env steps/s |")
print("|---|---|---|---|---|")
for name, s in stats.items():
    batch = ", ".join(str(b) for b in sorted(s["batch"]))
    rate = s["steps"] / s["seconds"] if s["seconds"] > 0 else float("nan")
    print(f"| {name} | {s['iterations']} | {batch} | {s['seconds']:.1f} | {rate:,.0f} |")
EOF
