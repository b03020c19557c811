#!/usr/bin/env bash
# Run a command that starts Ray with no network but loopback.
#
#     bench/ray_netns.sh .venv-rllib/bin/python -m baselines.train_rllib --timesteps 20000 --out runs/rllib
#
# Ray probes external and cloud-metadata addresses when it starts, even with usage stats off.
# This runs the command in a network namespace of its own with only `lo` up (as root, or in a
# user namespace otherwise), with HOME and Ray's temp dir in a scratch folder (RAY_SCRATCH, or a
# fresh one under /tmp that is removed afterwards), usage stats off. Every test, benchmark and
# example here that starts Ray goes through this script. Not for joining a cluster: use plain
# `ray start` / `--address` there (docs/scale_out.md).
set -euo pipefail
if [ $# -eq 0 ]; then
    echo "usage: $0 COMMAND [ARG...]" >&2
    exit 2
fi
for tool in unshare ip; do
    if ! command -v "$tool" >/dev/null 2>&1; then
        echo "ray_netns: '$tool' not found; install util-linux and iproute2 (make netns-tools)" >&2
        exit 127
    fi
done
keep=1
if [ -z "${RAY_SCRATCH:-}" ]; then
    RAY_SCRATCH="$(mktemp -d /tmp/raynet.XXXXXX)"
    keep=0
fi
mkdir -p "$RAY_SCRATCH/home" "$RAY_SCRATCH/ray"
export RAY_SCRATCH
export HOME="$RAY_SCRATCH/home"
export RAY_TMPDIR="$RAY_SCRATCH/ray"
export RAY_USAGE_STATS_ENABLED=0
export RAY_DISABLE_IMPORT_WARNING=1
export RAY_ENABLE_UV_RUN_RUNTIME_ENV=0
export FORMATION_RAY_NETNS=1
userns=()
if [ "$(id -u)" -ne 0 ]; then
    userns=(-r)   # a user namespace maps us to root inside, so that `ip link` may bring lo up
fi
status=0
unshare "${userns[@]}" -n -- bash -c 'ip link set lo up && exec "$@"' ray_netns "$@" || status=$?
if [ "$keep" -eq 0 ]; then
    rm -rf "$RAY_SCRATCH"
fi
exit "$status"
