#!/usr/bin/env bash
# Issue 10's experiment: six algorithms x nine generated locomotion datasets x 3 seeds x 100k steps,
# then Q-DOT's alpha ablation on hopper-medium-v5, through `qdot sweep` (finished runs are skipped,
# unfinished ones resume). Evaluation: the locomotion protocol (every 5,000 steps, 10 episodes).
#
#   CORES=1 nohup results/table1/run.sh >> results/table1/sweep.log 2>&1 &
#
# CORES: comma-separated CPU ids, one pinned single-threaded process each. QDOT_SRC: the source tree
# the runs use (a worktree checked out at a fixed commit, so that edits in progress elsewhere never
# reach a run; default: this checkout). The datasets must exist (`qdot data make ID`).
set -u
cd "$(dirname "$0")/../.."
ROOT=$PWD/results/table1
CORES=${CORES:-0,1}
SRC=${QDOT_SRC:-$PWD}
PY=${PY:-$PWD/.venv/bin/python}
DATASETS=$(for e in halfcheetah hopper walker2d; do for k in medium medium-replay medium-expert; do
  printf '%s,' "$e-$k-v5"; done; done | sed 's/,$//')
sweep() { (cd "$SRC" && PYTHONPATH="$SRC" "$PY" -m qdot.cli sweep --layout per_core --cores "$CORES" \
  --seeds 0,1,2 --steps 100000 "$@"); }
# cheapest first; AdvW last (its step is the slowest)
sweep --algos bc,pbc,td3bc,iql,qdot --datasets "$DATASETS" --root "$ROOT/runs"
sweep --algos qdot --datasets hopper-medium-v5 --grid alpha=1,5,20,100 --root "$ROOT/alpha"
sweep --algos advw --datasets "$DATASETS" --root "$ROOT/runs"
