#!/usr/bin/env bash
# Room for the install, checked before pip starts rather than found out minutes in.
# Measured on a fresh Python 3.11 venv (x86_64): .venv holds 10.7 GB when done (PyPI's
# torch is a CUDA build: 7.1 GB with its nvidia-* and triton wheels) and the staged install
# in the Makefile peaks at 11.5 GB, since pip keeps each step's downloaded wheels until
# that step ends. Under 11 GB free it cannot finish: stop with the figures. Under 12.5 GB
# it may not: say so and go on. An existing .venv only needs what it lacks: no check.
# Usage: scripts/check_disk.sh VENV_DIR
set -euo pipefail
venv=${1:?usage: check_disk.sh VENV_DIR}
[ -x "$venv/bin/python" ] && exit 0
[ "${VLINK_SKIP_DISK_CHECK:-0}" = 1 ] && exit 0
parent=$(dirname "$venv")
while [ ! -d "$parent" ]; do parent=$(dirname "$parent"); done
free_mb=$(df -Pm "$parent" | awk 'NR == 2 {print $4}')
free_gb=$(awk -v m="$free_mb" 'BEGIN {printf "%.1f", m / 1024}')
if [ "$free_mb" -lt $((11 * 1024)) ]; then
  echo "vlink: installing $venv needs about 11.5 GB of disk (10.7 GB when done); only" \
    "$free_gb GB is free on $(df -P "$parent" | awk 'NR == 2 {print $6}'): free some space" \
    "(or set VLINK_SKIP_DISK_CHECK=1 to try anyway)" >&2
  exit 1
fi
if [ "$free_mb" -lt $((25 * 512)) ]; then
  echo "vlink: note: $free_gb GB free; the install peaks near 11.5 GB, so it may run out" >&2
fi
