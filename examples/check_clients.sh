#!/usr/bin/env bash
# Runs the example clients against a real pegmarl-discriminator process and checks their output:
# the Python client (grpcio, examples/python/client.py) and `buf curl` (reflection), in plain
# text and then over TLS (a certificate from `pegmarl tls self-signed`).
#
# Needs python3 (with venv and pip), node and npm. Idempotent: the Python venv (.venv/) and buf
# (.tools/buf/) are created once and reused. The service binds a free loopback port and prints it
# on stdout, which this script reads from a pipe; no sleeps.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BUF_VERSION="1.76.0"
PY_PACKAGES=(grpcio grpcio-tools grpcio-health-checking)

log() { printf 'check_clients: %s\n' "$*" >&2; }
fail() { log "FAIL: $*"; exit 1; }

# PEGMARL_DISCRIMINATOR_BIN: a service binary to use as it is (scripts/test.sh passes the one
# `cargo test --workspace` has just built). Otherwise a dev-profile build (optimised, see
# Cargo.toml), fast enough for a handful of calls; a release build here cost CI ~5 minutes.
# PEGMARL_BIN likewise for the `pegmarl` binary (it makes the TLS certificate).
if [[ -n "${PEGMARL_DISCRIMINATOR_BIN:-}" && -n "${PEGMARL_BIN:-}" ]]; then
    BIN="$PEGMARL_DISCRIMINATOR_BIN"
    PEGMARL="$PEGMARL_BIN"
    [[ -x "$BIN" ]] || fail "PEGMARL_DISCRIMINATOR_BIN=$BIN is not an executable"
    [[ -x "$PEGMARL" ]] || fail "PEGMARL_BIN=$PEGMARL is not an executable"
else
    log "building pegmarl-discriminator and pegmarl (dev profile)"
    cargo build --quiet -p pegmarl-discriminator -p pegmarl
    BIN="$ROOT/target/debug/pegmarl-discriminator"
    PEGMARL="$ROOT/target/debug/pegmarl"
fi

if ! .venv/bin/python -c 'import grpc, grpc_tools, grpc_health' 2>/dev/null; then
    log "creating .venv with ${PY_PACKAGES[*]}"
    python3 -m venv .venv
    .venv/bin/pip install --quiet --upgrade pip
    .venv/bin/pip install --quiet "${PY_PACKAGES[@]}"
fi

BUF="$ROOT/.tools/buf/node_modules/.bin/buf"
if ! "$BUF" --version 2>/dev/null | grep -qx "$BUF_VERSION"; then
    log "installing @bufbuild/buf@$BUF_VERSION into .tools/buf"
    mkdir -p .tools/buf
    npm install --silent --no-save --no-audit --no-fund --prefix .tools/buf "@bufbuild/buf@$BUF_VERSION"
fi

WORK="$(mktemp -d)"
SVC_PID=""
cleanup() {
    if [[ -n "$SVC_PID" ]] && kill -0 "$SVC_PID" 2>/dev/null; then
        kill -TERM "$SVC_PID" 2>/dev/null || true
        wait "$SVC_PID" 2>/dev/null || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT

# start_service ARGS...: the service on a free loopback port (and ARGS); sets SVC_PID and ADDR.
start_service() {
    coproc SVC { exec "$BIN" --bfs-demos lava-2 --bfs-episodes 5 --bind 127.0.0.1:0 --print-addr \
        "$@" 2>"$WORK/service.log"; }
    SVC_PID=$SVC_PID
    if ! read -r -t 120 -u "${SVC[0]}" ADDR; then
        cat "$WORK/service.log" >&2 || true
        fail "the service did not print its address"
    fi
    log "service listening on $ADDR (pid $SVC_PID)"
}

# stop_service: SIGTERM (which writes a checkpoint when a directory is set) and a clean exit.
stop_service() {
    kill -TERM "$SVC_PID"
    wait "$SVC_PID" || fail "the service exited with status $?"
    SVC_PID=""
}

log "starting the service"
start_service --checkpoint-dir "$WORK/ckpt"

log "python client"
.venv/bin/python examples/python/client.py --addr "$ADDR" >"$WORK/python.out"
cat "$WORK/python.out"
grep -q '"scenario": "lava-2"' "$WORK/python.out" || fail "python client: no lava-2 Info"
grep -q '"mode": "MODE_PEGMARL"' "$WORK/python.out" || fail "python client: wrong mode"
grep -q '"shaped_rewards": \[' "$WORK/python.out" || fail "python client: no shaped rewards"

log "buf curl Info"
"$BUF" curl --protocol grpc --http2-prior-knowledge \
    "http://$ADDR/pegmarl.discriminator.v1.DiscriminatorService/Info" >"$WORK/buf_info.out"
cat "$WORK/buf_info.out"
grep -q '"scenario": "lava-2"' "$WORK/buf_info.out" || fail "buf curl Info: no lava-2"
grep -q '"personalDim": 2' "$WORK/buf_info.out" || fail "buf curl Info: no personal dims"

log "buf curl ShapedReward"
"$BUF" curl --protocol grpc --http2-prior-knowledge \
    -d '{"batch": {"agent": 0, "states": [0, 0], "actions": [1], "nextStates": [0, 0.11111111]}, "envRewards": [0]}' \
    "http://$ADDR/pegmarl.discriminator.v1.DiscriminatorService/ShapedReward" >"$WORK/buf_shaped.out"
cat "$WORK/buf_shaped.out"
grep -q '"shapedRewards"' "$WORK/buf_shaped.out" || fail "buf curl ShapedReward: no shaped rewards"

log "buf curl with a bad action gets INVALID_ARGUMENT naming the field and row"
if "$BUF" curl --protocol grpc --http2-prior-knowledge \
    -d '{"batch": {"agent": 0, "states": [0, 0], "actions": [7], "nextStates": [0, 0]}, "envRewards": [0]}' \
    "http://$ADDR/pegmarl.discriminator.v1.DiscriminatorService/ShapedReward" >"$WORK/buf_bad.out" 2>&1; then
    fail "a bad action was accepted"
fi
cat "$WORK/buf_bad.out"
grep -q 'invalid_argument' "$WORK/buf_bad.out" || fail "bad action: not INVALID_ARGUMENT"
grep -q 'batch.actions row 0' "$WORK/buf_bad.out" || fail "bad action: field and row not named"

log "stopping the service (SIGTERM writes a checkpoint)"
stop_service
[[ -f "$WORK/ckpt/discriminator.ckpt" ]] || fail "no checkpoint written on SIGTERM"

log "the same clients over TLS (self-signed certificate for 127.0.0.1)"
"$PEGMARL" tls self-signed --name 127.0.0.1 --out "$WORK/tls" >/dev/null
start_service --tls-cert "$WORK/tls/cert.pem" --tls-key "$WORK/tls/key.pem"
.venv/bin/python examples/python/client.py --addr "$ADDR" --ca "$WORK/tls/cert.pem" \
    >"$WORK/python_tls.out"
grep -q '"shaped_rewards": \[' "$WORK/python_tls.out" || fail "python client over TLS: no shaped rewards"
"$BUF" curl --protocol grpc --cacert "$WORK/tls/cert.pem" \
    "https://$ADDR/pegmarl.discriminator.v1.DiscriminatorService/Info" >"$WORK/buf_tls.out"
cat "$WORK/buf_tls.out"
grep -q '"scenario": "lava-2"' "$WORK/buf_tls.out" || fail "buf curl over TLS: no lava-2"
if "$BUF" curl --protocol grpc --http2-prior-knowledge \
    "http://$ADDR/pegmarl.discriminator.v1.DiscriminatorService/Info" >"$WORK/buf_plain.out" 2>&1; then
    fail "the TLS service answered plain text"
fi
stop_service
log "OK"
