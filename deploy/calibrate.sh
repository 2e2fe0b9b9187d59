#!/usr/bin/env bash
# Prints the uniformly random agent's per-target success rates on all six maps (SPEC §3's
# calibration check): deploy/calibrate.sh [EPISODES] [SEED]
set -euo pipefail
cd "$(dirname "$0")/.."
episodes=${1:-1000000}
seed=${2:-1}
deploy/build.sh calibrate
for map in studio studio-2n2h maze-2n2h studio-6n studio-3n3h studio-8n; do
    target/release/actor random --map "$map" --episodes "$episodes" --seed "$seed" --threads "$(nproc)"
    echo
done
