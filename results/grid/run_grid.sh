#!/usr/bin/env bash
# The issue-4 grid, one dataset and seed at a time (all six algorithms), pinned to one core.
# Usage: results/grid/run_grid.sh CORE ENV [ENV...]     e.g.  results/grid/run_grid.sh 1 hopper walker2d
# Resumable: `qdot sweep` skips finished runs and resumes unfinished ones.
set -u
cd "$(dirname "$0")/../.."
CORE=$1; shift
STEPS=${STEPS:-5000}
for seed in 0 1 2; do
  for env in "$@"; do
    for kind in medium medium-replay medium-expert; do
      .venv/bin/python -m qdot.cli sweep --algos bc,pbc,td3bc,iql,advw,qdot --datasets $env-$kind-v5 \
        --seeds $seed --steps $STEPS --root results/grid/runs --layout per_core --cores $CORE \
        -- --eval-interval 1000
    done
  done
done
