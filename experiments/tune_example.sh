#!/usr/bin/env bash
# The committed example of `realm-sim tune` (experiments/results/tune_example/): the built-in grid on two
# generated 20 s listener clips, 2 worker processes. Run from anywhere; takes a few minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
data=runs/tune_example_data
rm -rf "$data"
realm-sim dataset synth --out "$data" --clips 4 --seed 0 --duration-s 20 20
start=$(date +%s)
realm-sim tune --motion "$data"/train/clip_0000/listener.npz "$data"/train/clip_0001/listener.npz \
    --workers 2 --out experiments/results/tune_example --overwrite --no-progress
echo "tune wall time: $(( $(date +%s) - start )) s"
