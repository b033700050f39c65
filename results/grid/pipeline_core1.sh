#!/usr/bin/env bash
# Core-1 pipeline of this session (resumable: every step skips what is already done).
# ship Walker2d -> (re)make hopper & walker2d policy datasets -> grid on them, pinned to core 1.
set -u
cd "$(dirname "$0")/../.."
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
PY=.venv/bin/python
if ! grep -q medium_candidates qdot/behaviour/policies/Walker2d-v5/policies.json; then
  taskset -c 1 $PY -m qdot.behaviour.ship behaviour/walker2d Walker2d-v5 > behaviour/walker2d/ship.log 2>&1
fi
for env in hopper walker2d; do
  for kind in medium medium-replay expert medium-expert; do
    taskset -c 1 $PY -m qdot.cli data make $env-$kind-v5
  done
done
