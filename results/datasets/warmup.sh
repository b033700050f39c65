#!/bin/bash
# qdot's BC on the medium-replay files without SAC's uniform-random warm-up (make them first:
# python results/datasets/warmup.py make), 100k steps on D4RL's scale, into results/datasets/warmup/runs.
# One pinned single-threaded process (CORES, default 0); qdot sweep skips finished runs and resumes others.
#   halfcheetah-medium-replay: seeds 0-2 (the whole file's BC collapses there: 2.3 against the paper's 36.6);
#   hopper-medium-replay and walker2d-medium-replay: seed 0.  SEEDS_HC / SEEDS_OTHERS override.
# PART=iql instead: IQL on walker2d-medium-replay without the warm-up, seed 0 (where IQL and Q-DOT are furthest
# below the paper on a medium-replay row: 33.5 and 32.3 against 73.9 and 70.7).
set -euo pipefail
cd "$(dirname "$0")/../.."
D=${QDOT_DATA_DIR:-$HOME/.qdot/data}/derived
Q=${QDOT:-.venv/bin/qdot}
run() {
  "$Q" sweep --layout per_core --cores "${CORES:-0}" --algos "${3:-bc}" --datasets "$1" --seeds "$2" --steps 100000 \
    --root results/datasets/warmup/runs -- --ref-scale d4rl --eval-episodes 10 --eval-interval 5000
}
if [ "${PART:-bc}" = iql ]; then
  run "$D/walker2d-medium-replay-d4rl-v5-nowarmup.hdf5" 0 iql
  exit 0
fi
run "$D/halfcheetah-medium-replay-d4rl-v5-nowarmup.hdf5" "${SEEDS_HC:-0,1,2}"
run "$D/hopper-medium-replay-d4rl-v5-nowarmup.hdf5,$D/walker2d-medium-replay-d4rl-v5-nowarmup.hdf5" "${SEEDS_OTHERS:-0}"
