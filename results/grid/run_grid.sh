#!/usr/bin/env bash
# The issue-4 grid, one dataset and seed at a time (all six algorithms), pinned to one core.
# Usage: results/grid/run_grid.sh CORE ENV [ENV...]     e.g.  results/grid/run_grid.sh 1 hopper walker2d
# Resumable: `qdot sweep` skips finished runs and resumes unfinished ones.
set -u
cd "$(dirname "$0")/../.."
CORE=$1; shift
items=()
for seed in 0 1 2; do
  for env in "$@"; do
    for kind in medium medium-replay medium-expert; do
      items+=("$env-$kind-v5:$seed")
    done
  done
done
exec results/grid/run_list.sh "$CORE" "${items[@]}"
