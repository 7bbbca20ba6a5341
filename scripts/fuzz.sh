#!/usr/bin/env bash
# Property-based fuzzing of every parser that takes outside bytes (tests/tests/fuzz.rs): the
# trajectory chunk, the discriminator's request validation (structured and from raw protobuf
# bytes), the plain demonstration importer, the demonstration directory reader, run config
# files and the checkpoint reader. `cargo test` runs each target for 64 cases; this script runs
# each for MINUTES minutes (rounds of PEGMARL_FUZZ_CASES cases, a new seed each round) and
# prints the cases every target ran. A failure prints the shrunk input and exits non-zero.
#
# Usage: scripts/fuzz.sh [MINUTES [THREADS]]   (default 10 minutes per target, 2 at a time)
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-10}
threads=${2:-2}
export PEGMARL_FUZZ_SECONDS=$((minutes * 60))
export PEGMARL_FUZZ_CASES=${PEGMARL_FUZZ_CASES:-1000}
cargo test --release -p pegmarl-tests --test fuzz -- --nocapture --test-threads "$threads" 2>&1 |
    grep -E '^fuzz |^test |panicked|minimal failing|test result'
