#!/usr/bin/env bash
# Q-DOT's alpha sweep on hopper-medium-v5 (alpha 1, 5, 100 from the paper's set; the alpha = 20 point is the
# grid's default Q-DOT runs), 3 seeds, same steps and evaluation as the grid. Usage: run_alpha.sh CORES. Resumable.
set -u
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-5000}
.venv/bin/python -m qdot.cli sweep --algos qdot --datasets hopper-medium-v5 --seeds 0,1,2 \
  --grid alpha=1,5,100 --steps $STEPS --root results/alpha/runs --layout per_core --cores $1 \
  -- --eval-interval 1000
