#!/usr/bin/env bash
# Checks the deployment files against a built binary:
# - the systemd units with `systemd-analyze verify` (ExecStart pointed at the binary),
# - the Kubernetes manifests with `kubectl kustomize` (offline: renders, no cluster needed),
# - the deployment's run.toml with `pegmarl config check`.
# Usage: deploy/check.sh [PEGMARL_BINARY]   (default target/debug/pegmarl)
# A tool that is not installed is reported and skipped; any failure exits non-zero.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
pegmarl=$(realpath "${1:-$root/target/debug/pegmarl}")
[ -x "$pegmarl" ] || { echo "no pegmarl binary at $pegmarl (cargo build -p pegmarl)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$pegmarl" config check "$root/deploy/k8s/run.toml" > /dev/null
echo "ok: deploy/k8s/run.toml"

if command -v systemd-analyze > /dev/null; then
    for unit in "$root"/deploy/systemd/*.service "$root"/deploy/systemd/*.target; do
        sed "s|/usr/local/bin/pegmarl|$pegmarl|g" "$unit" > "$tmp/$(basename "$unit")"
    done
    # verify wants the units' EnvironmentFile and users to exist only at run time; it checks
    # syntax, dependencies and that ExecStart is executable.
    (cd "$tmp" && systemd-analyze verify ./*.service ./*.target)
    echo "ok: deploy/systemd"
else
    echo "skipped: deploy/systemd (no systemd-analyze)"
fi

if command -v kubectl > /dev/null; then
    kubectl kustomize "$root/deploy/k8s" > "$tmp/k8s.yaml"
    echo "ok: deploy/k8s ($(grep -c '^kind:' "$tmp/k8s.yaml") objects)"
else
    echo "skipped: deploy/k8s (no kubectl)"
fi
