#!/usr/bin/env bash
# Runs every shell block of README.md, docs/*.md and deploy/*/README.md as written, each page in
# a scratch copy of the repository, shortened by PEGMARL_MAX_STEPS / PEGMARL_MAX_EPISODES, and
# fails naming the page and line of a block that fails; blocks marked
# `<!-- check-docs: skip: REASON -->` are listed with their reasons. Then checks documented
# defaults against the program's --help and the quick-start run's TensorBoard scalars against
# its metrics.csv (read with TensorBoard, installed into the project's .venv/). How it works:
# scripts/check_docs.py.
#
# Usage: scripts/check_docs.sh [--list] [PAGE ...]
# PEGMARL_BIN_DIR: the directory of built pegmarl binaries (scripts/test.sh passes the one the
# test run built); otherwise a dev-profile build.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
log() { printf 'check_docs: %s\n' "$*" >&2; }

if [[ -z "${PEGMARL_BIN_DIR:-}" ]]; then
    log "building the pegmarl binaries (dev profile)"
    cargo build --quiet --locked -p pegmarl -p pegmarl-discriminator -p pegmarl-learner -p pegmarl-actor
    PEGMARL_BIN_DIR="$(cargo metadata --format-version 1 --no-deps |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')/debug"
fi

if ! .venv/bin/python -c 'import tensorboard' 2>/dev/null; then
    log "installing tensorboard into .venv"
    [[ -x .venv/bin/python ]] || python3 -m venv .venv
    .venv/bin/pip install --quiet tensorboard
fi

exec python3 scripts/check_docs.py --bin-dir "$PEGMARL_BIN_DIR" --venv .venv "$@"
