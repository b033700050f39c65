#!/usr/bin/env bash
# Core-0 pipeline of this session (resumable): HalfCheetah-v5 SAC is stopped at the 400k snapshot
# (the CPU budget of this session), shipped, its datasets made, then the halfcheetah grid and
# Q-DOT's alpha sweep run on core 0.
set -u
cd "$(dirname "$0")/../.."
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
PY=.venv/bin/python
STOP_STEP=${STOP_STEP:-400000}
while ! grep -q "\"step\": $STOP_STEP," behaviour/halfcheetah/evals.jsonl; do sleep 10; done
sleep 20  # let the state written at the same step land
pkill -f "qdot.behaviour.train --env-id HalfCheetah-v5"
sleep 2
if ! grep -q medium_candidates qdot/behaviour/policies/HalfCheetah-v5/policies.json 2>/dev/null; then
  taskset -c 0 $PY -m qdot.behaviour.ship behaviour/halfcheetah HalfCheetah-v5 > behaviour/halfcheetah/ship.log 2>&1
fi
for kind in medium medium-replay expert medium-expert; do
  taskset -c 0 $PY -m qdot.cli data make halfcheetah-$kind-v5
done
results/grid/run_grid.sh 0 halfcheetah
results/alpha/run_alpha.sh 0
