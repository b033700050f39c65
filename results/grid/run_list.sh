#!/usr/bin/env bash
# Part of the issue-4 grid as an explicit list (used to balance the two cores at the end of the session).
# Usage: results/grid/run_list.sh CORE DATASET:SEED [DATASET:SEED ...]. Resumable, like run_grid.sh.
set -u
cd "$(dirname "$0")/../.."
CORE=$1; shift
STEPS=${STEPS:-5000}
for item in "$@"; do
  .venv/bin/python -m qdot.cli sweep --algos bc,pbc,td3bc,iql,advw,qdot --datasets ${item%%:*} \
    --seeds ${item##*:} --steps $STEPS --root results/grid/runs --layout per_core --cores $CORE \
    -- --eval-interval 1000
done
