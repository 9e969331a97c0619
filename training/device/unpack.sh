#!/usr/bin/env bash
# Unpack what the device call brought back into training/runs/<name> (and its policy into
# weights/<name> when asked): bash training/device/unpack.sh FILES_AT NAME [--weights]
set -euo pipefail
src="$1"; name="$2"
root="$(git rev-parse --show-toplevel)"
dst="$root/training/runs/$name"
mkdir -p "$dst"
tar -C "$dst" -xzf "$src/run.tar.gz"
cp "$src/log.txt" "$dst/device_log.txt"
if [ "${3:-}" = "--weights" ]; then
  mkdir -p "$root/weights/$name" && cp "$dst"/policy/* "$root/weights/$name/"
fi
echo "unpacked into $dst"
