#!/usr/bin/env bash
# The project's test command (README "Quick start", and what .ci/run runs).
#
# 1. the Rust test suite of every crate: `cargo test --workspace`;
# 2. the client examples against a real running discriminator service (Python grpcio client and
#    `buf curl`), when examples/check_clients.sh exists. That script installs what it needs itself
#    (a Python venv under .venv/, buf from the npm registry under .tools/).
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --workspace --locked

if [[ -x examples/check_clients.sh ]]; then
    # The service binary the test run above built (discriminator-svc's binary tests need it).
    PEGMARL_DISCRIMINATOR_BIN="$(cargo metadata --format-version 1 --no-deps |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')/debug/pegmarl-discriminator" \
        examples/check_clients.sh
fi
