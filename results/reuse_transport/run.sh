#!/usr/bin/env bash
# Score effect of --reuse-transport (issue 5's rule for speed options): Q-DOT on hopper-medium-v5,
# 3 seeds, the grid's protocol (5k steps, 10 episodes every 1k); compare with
# results/grid/runs/qdot/hopper-medium-v5 (the paper's order).
set -u
cd "$(dirname "$0")/../.."
.venv/bin/python -m qdot.cli sweep --algos qdot --datasets hopper-medium-v5 --seeds 0,1,2 --steps 5000 \
  --root results/reuse_transport/runs --layout per_core -- --eval-interval 1000 --reuse-transport
