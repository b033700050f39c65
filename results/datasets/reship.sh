#!/usr/bin/env bash
# Re-ship one environment's behaviour policies after more SAC training, remake its five datasets and
# refresh the README's dataset table (the other domains keep their committed info.json entries).
# Usage: results/datasets/reship.sh ENV ENV_ID    e.g.  results/datasets/reship.sh walker2d Walker2d-v5
# Uses both cores (two single-threaded pinned processes). Rerunnable: every step overwrites its output.
set -eu
cd "$(dirname "$0")/../.."
ENV=$1; ENV_ID=$2
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
PY=.venv/bin/python
taskset -c 0 $PY -m qdot.behaviour.ship behaviour/$ENV $ENV_ID 2>&1 | grep -v settotalmass | tee behaviour/$ENV/ship.log
MAKE=".venv/bin/qdot data make"
(taskset -c 0 $MAKE $ENV-medium-v5 --force && taskset -c 0 $MAKE $ENV-medium-replay-v5 --force) &
(taskset -c 1 $MAKE $ENV-expert-v5 --force && taskset -c 1 $MAKE $ENV-random-v5 --force) &
wait
# medium-expert concatenates the two cached files just made (--force would remake them too)
rm -f "${QDOT_DATA_DIR:-$HOME/.qdot/data}/generated/$ENV-medium-expert-v5.hdf5"
taskset -c 0 $MAKE $ENV-medium-expert-v5
$PY results/datasets/make_table.py > results/datasets/table.md
