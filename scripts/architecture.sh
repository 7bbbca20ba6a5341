#!/usr/bin/env bash
# The house rules code can check (docs/ARCHITECTURE.md), with the listing printed: no import
# circle in any crate, and every function over 60 lines (the limit is 80 in learner/, actor/,
# discriminator-svc/ and cli/src/cmd/train/). Part of the test suite (`cargo test`) too.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test -q -p pegmarl-tests --test architecture -- --nocapture --test-threads 1
