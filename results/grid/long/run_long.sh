#!/usr/bin/env bash
# Investigation of the grid's disagreement with the paper: the same IQL and Q-DOT on hopper-medium-v5
# with 6x the grid's step budget (30k steps), pinned to one core. Resumable; finished runs are skipped.
# Usage: run_long.sh CORE [SEEDS]   (seed 0 was run first, seeds 1,2 in a later session)
set -u
cd "$(dirname "$0")/../../.."
.venv/bin/python -m qdot.cli sweep --algos iql,qdot --datasets hopper-medium-v5 --seeds ${2:-0,1,2} --steps 30000 \
  --root results/grid/long/runs --layout per_core --cores ${1:-1} -- --eval-interval 5000
