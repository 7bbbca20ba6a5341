#!/usr/bin/env bash
# The deployment files, run as a user would (part of the test command, scripts/test.sh):
# 1. deploy/check.sh: the systemd units, Kubernetes manifests and run.toml against the built
#    binary (a tool that is not installed is reported as skipped);
# 2. deploy/local/launch.sh: a short lava-2 run as separate processes (20,000 steps, 2 actors,
#    bounded by a timeout); it must exit 0 with metrics.csv written and every process it
#    started gone.
# Usage: scripts/deploy_checks.sh [PEGMARL_BINARY]   (default target/debug/pegmarl)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
pegmarl=$(realpath "${1:-$root/target/debug/pegmarl}")
[ -x "$pegmarl" ] || { echo "no pegmarl binary at $pegmarl (cargo build -p pegmarl)" >&2; exit 1; }

bash "$root/deploy/check.sh" "$pegmarl"

run=$(mktemp -d)
trap 'rm -rf "$run"' EXIT
PEGMARL="$pegmarl" timeout 300 bash "$root/deploy/local/launch.sh" "$run/launch" 2 20000 > "$run/out" 2>&1 || {
    echo "deploy/local/launch.sh failed (exit $?):" >&2
    cat "$run/out" >&2
    exit 1
}
rows=$(($(wc -l < "$run/launch/metrics.csv") - 1))
[ "$rows" -ge 4 ] || { echo "deploy/local/launch.sh: $rows metrics rows, expected >= 4" >&2; exit 1; }
left=$(pgrep -f -- "$run/launch" || true)
[ -z "$left" ] || { echo "deploy/local/launch.sh left processes behind: $left" >&2; exit 1; }
echo "ok: deploy/local/launch.sh ($rows iterations, every process gone)"
