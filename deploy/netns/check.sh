#!/usr/bin/env bash
# Two "hosts" on one machine: network namespaces A (learner host) and B (actor host) joined by
# a veth pair on a private /30. A runs the discriminator service on its own loopback, the
# learner with its gRPC ingest on A's veth address, and actor 0 over iceoryx2; B runs actor 1
# over gRPC. Checks the learner's final report against the actors' reports, and that B reaches
# A only through the veth address. Needs root (ip netns) and jq. See deploy/netns/README.md.
# Usage: deploy/netns/check.sh [PEGMARL_BINARY]   (default target/debug/pegmarl)
# Environment: PEGMARL_NETNS_ITERATIONS (default 6), PEGMARL_NETNS_TIMEOUT_S (default 300),
# PEGMARL_NETNS_KEEP=1 keeps the work directory (logs, config, run dir) even on success,
# PEGMARL_NETNS_TLS=1 runs the gRPC route over TLS: the learner gets a self-signed certificate
# for A's veth address ([transport.grpc_tls] cert/key, no --grpc-allow-insecure-bind) and host B
# a config of its own with only the certificate as its CA.
set -euo pipefail

refuse() {
    echo "netns check: $*" >&2
    exit 2
}
fail() {
    echo "netns check FAILED: $*" >&2
    exit 1
}

pegmarl=${1:-target/debug/pegmarl}
iterations=${PEGMARL_NETNS_ITERATIONS:-6}
limit_s=${PEGMARL_NETNS_TIMEOUT_S:-300}
[[ $iterations =~ ^[1-9][0-9]*$ ]] || refuse "PEGMARL_NETNS_ITERATIONS must be a positive integer, got '$iterations'"
tls=${PEGMARL_NETNS_TLS:-0}
[[ $tls == 0 || $tls == 1 ]] || refuse "PEGMARL_NETNS_TLS must be 0 or 1, got '$tls'"
[[ $limit_s =~ ^[1-9][0-9]*$ ]] || refuse "PEGMARL_NETNS_TIMEOUT_S must be a positive integer, got '$limit_s'"
[[ $(id -u) -eq 0 ]] || refuse "needs root to create network namespaces (run it with sudo)"
command -v ip > /dev/null || refuse "the ip command (iproute2) is not installed"
ip netns list > /dev/null 2>&1 || refuse "ip netns is unavailable on this system"
command -v jq > /dev/null || refuse "jq is needed to read the JSON reports"
command -v timeout > /dev/null || refuse "timeout (coreutils) is needed"
[[ -x $pegmarl ]] || refuse "no executable at $pegmarl (build it with: cargo build -p pegmarl)"
pegmarl=$(cd "$(dirname "$pegmarl")" && pwd)/$(basename "$pegmarl")

# Names carry the shell's pid so that concurrent runs never collide.
tag=pm$$
ns_a=${tag}_learner
ns_b=${tag}_actor
veth_a=${tag}a
veth_b=${tag}b
# A /30 of 10.213.0.0/16 chosen from the pid: A is .1, B is .2 of it. The addresses exist
# only inside the two namespaces, so they cannot clash with the host's routes.
net=$(( ($$ % 16384) * 4 ))
addr_a=10.213.$(( net / 256 )).$(( net % 256 + 1 ))
addr_b=10.213.$(( net / 256 )).$(( net % 256 + 2 ))

prefix=pmnetns$$_
work=$(mktemp -d "${TMPDIR:-/tmp}/pegmarl-netns.XXXXXX")
pids=()
ok=0

# SIGTERM (the processes' shutdown signal), then SIGKILL if it is still there after 30 s;
# returns the process's exit status.
stop_pid() {
    local pid=$1 deadline=$((SECONDS + 30))
    kill -TERM "$pid" 2> /dev/null
    while kill -0 "$pid" 2> /dev/null && ((SECONDS < deadline)); do sleep 0.1; done
    kill -KILL "$pid" 2> /dev/null
    wait "$pid" 2> /dev/null
}

# Drops a reaped pid from the list, so that cleanup never signals a reused pid.
forget() {
    local keep=() pid
    for pid in "${pids[@]}"; do [[ $pid == "$1" ]] || keep+=("$pid"); done
    pids=("${keep[@]}")
}

cleanup() {
    set +e
    for pid in "${pids[@]}"; do stop_pid "$pid"; done
    # Anything still inside our namespaces was started by this script (nothing else knows them).
    for ns in "$ns_a" "$ns_b"; do
        for pid in $(ip netns pids "$ns" 2> /dev/null); do kill -KILL "$pid" 2> /dev/null; done
        ip netns del "$ns" 2> /dev/null
    done
    # iceoryx2 leaves its global management segment behind; the prefix is this run's alone.
    rm -rf "/dev/shm/${prefix}"* "/tmp/iceoryx2/${prefix}"*
    if ((ok)) && [[ ${PEGMARL_NETNS_KEEP:-0} != 1 ]]; then
        rm -rf "$work"
    else
        echo "netns check: logs and run directory kept in $work" >&2
    fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

tail_logs() {
    local f
    for f in "$work"/logs/*.log; do
        echo "--- $(basename "$f") (last lines)" >&2
        tail -n 8 "$f" | sed 's/\x1b\[[0-9;]*m//g' >&2
    done
}

# 1. The two hosts. Deleting a namespace removes its end of the veth pair and with it the pair.
ip netns add "$ns_a"
ip netns add "$ns_b"
ip link add "$veth_a" netns "$ns_a" type veth peer name "$veth_b" netns "$ns_b"
ip -n "$ns_a" addr add "$addr_a/30" dev "$veth_a"
ip -n "$ns_b" addr add "$addr_b/30" dev "$veth_b"
for ns in "$ns_a" "$ns_b"; do ip -n "$ns" link set lo up; done
ip -n "$ns_a" link set "$veth_a" up
ip -n "$ns_b" link set "$veth_b" up

# 2. A small run: two actors, a budget of a few iterations, a run id and prefix of its own.
mkdir -p "$work/logs"
config=$work/run.toml
"$pegmarl" config preset --scenario lava-2 --mode pegmarl > "$config"
buffer_steps=$(sed -n 's/^buffer_steps = //p' "$config")
[[ $buffer_steps =~ ^[0-9]+$ ]] || fail "no ppo.buffer_steps in the preset"
budget=$((iterations * buffer_steps))
sed -i -e "s/^total_env_steps = .*/total_env_steps = $budget/" \
       -e "s/^count = .*/count = 2/" \
       -e "s/^run_id = .*/run_id = \"netns-$$\"/" \
       -e "s/^prefix = .*/prefix = \"$prefix\"/" "$config"
# Host B reads its own copy of the config (with TLS it differs: the CA, not the key).
actor_config=$work/actor-b.toml
insecure=(--grpc-allow-insecure-bind)
if ((tls)); then
    "$pegmarl" tls self-signed --name "$addr_a" --out "$work/tls" > /dev/null
    cp "$config" "$actor_config"
    # The preset has an empty [transport.grpc_tls] table: fill it in each copy.
    sed -i "/^\[transport.grpc_tls\]$/a cert = \"$work/tls/cert.pem\"\nkey = \"$work/tls/key.pem\"" "$config"
    sed -i "/^\[transport.grpc_tls\]$/a ca = \"$work/tls/cert.pem\"" "$actor_config"
    grep -q '^key = ' "$config" || fail "no [transport.grpc_tls] table in the preset to fill in"
    insecure=()
else
    cp "$config" "$actor_config"
fi
"$pegmarl" config check "$config" > /dev/null
"$pegmarl" config check "$actor_config" > /dev/null

# Exit status of a TCP connect from a namespace to HOST PORT (bash's /dev/tcp), within 5 s.
connects() { ip netns exec "$1" timeout 5 bash -c "exec 3<>/dev/tcp/$2/$3" 2> /dev/null; }

# Reads the first line a process writes on a fifo, within the deadline; then drains the rest
# into FILE so that the writer never blocks. Sets the variable named by $1 to the line and
# drain_pid to the pid of the copy (FILE is complete once it exits).
first_line() {
    local var=$1 fifo=$2 file=$3 what=$4 fd line
    exec {fd}< "$fifo"
    if ! IFS= read -r -t 60 line <&"$fd"; then
        tail_logs
        fail "no $what within 60 s"
    fi
    cat <&"$fd" > "$file" &
    drain_pid=$!
    exec {fd}<&-
    printf -v "$var" '%s' "$line"
}

# Background processes are started as plain commands, not through shell functions: `ip netns
# exec` becomes the program itself, so $! is the pid that gets the stop signal.
# 3. Host A: the discriminator service on A's loopback; it prints its address once listening.
mkfifo "$work/disc.fifo" "$work/learner.fifo"
ip netns exec "$ns_a" "$pegmarl" discriminator --config "$config" --bfs-demos lava-2 --bind 127.0.0.1:0 \
    --print-addr --checkpoint-dir "$work/run/checkpoints/discriminator" \
    > "$work/disc.fifo" 2> "$work/logs/discriminator.log" &
pids+=("$!")
first_line disc_addr "$work/disc.fifo" "$work/disc.out" "discriminator address"
disc_port=${disc_addr##*:}

# The learner serves gRPC on A's veth address (port 0: the kernel picks; --progress-json
# prints {"grpc_addr": ...} first, before the first weights go out). timeout bounds the run.
timeout --signal=TERM --kill-after=30 "$limit_s" \
    ip netns exec "$ns_a" "$pegmarl" learner --config "$config" --run-dir "$work/run" \
    --discriminator "http://$disc_addr" --grpc-bind "$addr_a:0" "${insecure[@]}" \
    --progress-json --report-json > "$work/learner.fifo" 2> "$work/logs/learner.log" &
learner=$!
pids+=("$learner")
first_line grpc_line "$work/learner.fifo" "$work/learner.out" "learner grpc address"
learner_drain=$drain_pid
grpc_addr=$(jq -er '.grpc_addr' <<< "$grpc_line") || fail "learner's first line is not its grpc address: $grpc_line"
[[ ${grpc_addr%:*} == "$addr_a" ]] || fail "learner serves on $grpc_addr, expected $addr_a:PORT"

# Separation, checked before any actor starts (the learner serves until the budget is spent,
# which needs the actors). The service listens on A's loopback, so A reaches it there; B's
# 127.0.0.1 is B's own loopback (nothing listens), and the service is not on A's veth address
# either. B does reach the learner's gRPC port on A's veth address.
connects "$ns_a" 127.0.0.1 "$disc_port" || fail "the discriminator is not reachable on A's own loopback (port $disc_port)"
! connects "$ns_b" 127.0.0.1 "$disc_port" || fail "B reaches 127.0.0.1:$disc_port: the namespaces share a loopback"
! connects "$ns_b" "$addr_a" "$disc_port" || fail "B reaches the discriminator on $addr_a:$disc_port"
connects "$ns_b" "$addr_a" "${grpc_addr##*:}" || fail "B cannot reach the learner's grpc port at $grpc_addr"
separation="from B: grpc $grpc_addr open, 127.0.0.1:$disc_port and $addr_a:$disc_port closed"

# 4. Actor 0 on host A, over iceoryx2.
ip netns exec "$ns_a" "$pegmarl" actor --config "$config" --actor-id 0 --report-json \
    > "$work/actor-0.out" 2> "$work/logs/actor-0.log" &
actor0=$!
pids+=("$actor0")

# 5. Host B: actor 1 over gRPC to A's veth address.
# The learner wrote the run's ingest token (grpc.token) before it served; B reads it there.
ip netns exec "$ns_b" "$pegmarl" actor --config "$actor_config" --actor-id 1 --learner-grpc "http://$grpc_addr" \
    --grpc-token-file "$work/run/grpc.token" --report-json > "$work/actor-1.out" 2> "$work/logs/actor-1.log" &
actor1=$!
pids+=("$actor1")

# 6. The learner stops when the budget is spent; then the actors, and their reports.
set +e
wait "$learner"
learner_rc=$?
set -e
forget "$learner"
if ((learner_rc != 0)); then
    tail_logs
    ((learner_rc == 124)) && fail "the learner did not finish within ${limit_s} s"
    fail "the learner exited with status $learner_rc"
fi
for pid in "$actor0" "$actor1"; do
    set +e
    stop_pid "$pid"
    rc=$?
    set -e
    forget "$pid"
    ((rc == 0)) || { tail_logs; fail "actor with pid $pid exited with status $rc"; }
done
wait "$learner_drain"
report=$(grep -h '"report":"learner"' "$work/learner.out" | tail -n 1)
a0=$(grep -h '"report":"actor"' "$work/actor-0.out" | tail -n 1)
a1=$(grep -h '"report":"actor"' "$work/actor-1.out" | tail -n 1)
[[ -n $report ]] || { tail_logs; fail "the learner printed no report"; }
[[ -n $a0 && -n $a1 ]] || { tail_logs; fail "an actor printed no report (actor 0: '${a0}', actor 1: '${a1}')"; }

# 7. The checks.
n() { jq -er "$1" <<< "$2"; }
iters=$(n .iterations "$report")
steps=$(n .env_steps "$report")
received=$(n .chunks_received "$report")
remote=$(n .chunks_remote "$report")
rejected=$(n .chunks_rejected "$report")
gaps=$(n '[.per_actor[].sequence_gaps] | add // 0' "$report")
recv1=$(n '[.per_actor[] | select(.actor_id == 1) | .received] | add // 0' "$report")
recv0=$(n '[.per_actor[] | select(.actor_id == 0) | .received] | add // 0' "$report")
pub0=$(n .chunks_published "$a0")
pub1=$(n .chunks_published "$a1")
((iters == iterations && steps == budget)) || fail "budget not finished: $iters iterations, $steps steps (want $iterations, $budget): $report"
((rejected == 0)) || fail "$rejected chunks rejected: $report"
((gaps == 0)) || fail "$gaps sequence gaps (chunks lost): $report"
((remote > 0)) || fail "no chunk came over grpc: $report"
((remote == recv1)) || fail "remote chunks ($remote) are not actor 1's ($recv1): $report"
((recv0 > 0)) || fail "no chunk from the local actor 0: $report"
((recv0 == pub0 && recv1 == pub1)) || fail "received 0:$recv0 1:$recv1, published 0:$pub0 1:$pub1: $report"
((received == pub0 + pub1)) || fail "received $received, published $((pub0 + pub1)): $report"
route=plain
if ((tls)); then
    sed 's/\x1b\[[0-9;]*m//g' "$work/logs/learner.log" | grep -q 'learner grpc ingest listening.* tls=true' \
        || fail "the learner's ingest did not say tls=true"
    route=tls
fi

ok=1
echo "netns check ok: $iters iterations, $steps env steps; chunks received $received = published" \
    "(actor 0 iceoryx2 in $ns_a: $pub0, actor 1 grpc ($route) from $ns_b: $pub1), remote $remote," \
    "rejected 0; $separation"
