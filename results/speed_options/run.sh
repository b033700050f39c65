#!/usr/bin/env bash
# Score effect of both speed options together (issue 5's rule for speed options):
# --reuse-transport --advantage-critic target, Q-DOT on hopper-medium-v5, 3 seeds, the grid's protocol
# (5k steps, 10 episodes every 1k); compare with results/grid/runs/qdot/hopper-medium-v5 (the paper's
# order and critic) and results/reuse_transport (reuse only). CORES (default 0) pins the runs.
set -u
cd "$(dirname "$0")/../.."
.venv/bin/python -m qdot.cli sweep --algos qdot --datasets hopper-medium-v5 --seeds 0,1,2 --steps 5000 \
  --root results/speed_options/runs --layout per_core --cores "${CORES:-0}" -- \
  --eval-interval 1000 --reuse-transport --advantage-critic target
