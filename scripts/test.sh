#!/usr/bin/env bash
# The project's test command (README "Quick start", and what .ci/run runs).
#
# 1. the Rust test suite of every crate: `cargo test --workspace`;
# 2. the client examples against a real running discriminator service (Python grpcio client and
#    `buf curl`), when examples/check_clients.sh exists. That script installs what it needs itself
#    (a Python venv under .venv/, buf from the npm registry under .tools/);
# 3. the deployment files as a user runs them (scripts/deploy_checks.sh: deploy/check.sh and a
#    short deploy/local/launch.sh run that must exit with every process gone);
# 4. every shell block of README.md, docs/*.md and deploy/*/README.md as written, shortened by
#    PEGMARL_MAX_STEPS / PEGMARL_MAX_EPISODES (scripts/check_docs.sh: the blocks run and skipped,
#    with the reason of each skip), the documented defaults and figures against the program's
#    own output, and the quick-start run's TensorBoard scalars against its metrics.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

# Each step says how long it took (the build is most of a fresh clone's time).
step() {
    local what="$1" started=$SECONDS
    shift
    "$@"
    printf 'test.sh: %s: %d s\n' "$what" $((SECONDS - started)) >&2
}

step "build" cargo test --workspace --locked --no-run
step "cargo test" cargo test --workspace --locked

# The binaries the test run above built (the discriminator's and the CLI's tests need them).
TARGET_DIR="$(cargo metadata --format-version 1 --no-deps |
    python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"

if [[ -x examples/check_clients.sh ]]; then
    step "client examples" env PEGMARL_DISCRIMINATOR_BIN="$TARGET_DIR/debug/pegmarl-discriminator" \
        PEGMARL_BIN="$TARGET_DIR/debug/pegmarl" \
        examples/check_clients.sh
fi

step "deploy files" scripts/deploy_checks.sh "$TARGET_DIR/debug/pegmarl"

step "docs" env PEGMARL_BIN_DIR="$TARGET_DIR/debug" scripts/check_docs.sh
printf 'test.sh: everything passed in %d s\n' $SECONDS >&2
