#!/usr/bin/env bash
# Issue 10's experiment: six algorithms x nine generated locomotion datasets x 3 seeds x 100k steps,
# then Q-DOT's alpha ablation on hopper-medium-v5, through `qdot sweep` (finished runs are skipped,
# unfinished ones resume). Evaluation: the locomotion protocol (every 5,000 steps, 10 episodes).
#
#   CORES=1 nohup results/table1/run.sh >> results/table1/sweep.log 2>&1 &
#   # or the parts side by side, one core each. Their run directories are disjoint, and two sweeps
#   # must never share a part (nothing locks a run directory against a second process):
#   CORES=1 PARTS=grid nohup results/table1/run.sh >> results/table1/sweep.log 2>&1 &
#   CORES=0 PARTS="alpha advw" nohup results/table1/run.sh >> results/table1/sweep_alpha.log 2>&1 &
#   # (grid is ~16 core-hours, alpha + advw ~20: the two cores finish at about the same time)
#
# CORES: comma-separated CPU ids, one pinned single-threaded process each. QDOT_SRC: the source tree
# the runs use (a worktree checked out at a fixed commit, so that edits in progress elsewhere never
# reach a run; default: this checkout). PARTS: which of probe (IQL on hopper-medium-v5 only), clip (Q-DOT --clip-transport
# on hopper-medium-v5), transport (Q-DOT on medium-replay, seed 0), grid (BC, 10%BC, TD3+BC, IQL, Q-DOT), alpha
# (the ablation) and advw (AdvW's column) to run, in that order (default: all three). ADVW_DATASETS:
# the comma-separated datasets of the advw part (default: all nine), so that two cores can share
# AdvW's column on disjoint datasets. SEEDS: the comma-separated seeds of every part (default 0,1,2),
# so that two cores can also share one dataset's seeds. The datasets must exist (`qdot data make ID`).
set -u
cd "$(dirname "$0")/../.."
ROOT=$PWD/results/table1
CORES=${CORES:-0,1}
SRC=${QDOT_SRC:-$PWD}
PY=${PY:-$PWD/.venv/bin/python}
PARTS=${PARTS:-grid alpha advw}
DATASETS=$(for e in halfcheetah hopper walker2d; do for k in medium medium-replay medium-expert; do
  printf '%s,' "$e-$k-v5"; done; done | sed 's/,$//')
sweep() { (cd "$SRC" && PYTHONPATH="$SRC" "$PY" -m qdot.cli sweep --layout per_core --cores "$CORES" \
  --seeds "${SEEDS:-0,1,2}" --steps 100000 "$@"); }
for part in $PARTS; do
  case $part in
    # cheapest first; AdvW last (its step is the slowest)
    # IQL on hopper-medium-v5, the ablation's dataset, ahead of its turn in the grid: with the
    # ablation's alpha = 20 runs (Q-DOT's default) it shows early how IQL and Q-DOT compare with BC there
    probe) sweep --algos iql --datasets hopper-medium-v5 --root "$ROOT/runs" ;;
    # the open question the paper leaves (SPEC 3): Q-DOT with T clipped to the action box before the
    # policy step (--clip-transport), hopper-medium-v5, against the default (unclipped) alpha = 20 runs
    clip) sweep --algos qdot --datasets hopper-medium-v5 --root "$ROOT/clip" -- --clip-transport ;;
    # Q-DOT on the medium-replay datasets, seed 0: the runs the transport figure reads (checkpoints
    # kept), ahead of their turn in the grid
    transport) sweep --algos qdot --datasets halfcheetah-medium-replay-v5,hopper-medium-replay-v5,walker2d-medium-replay-v5 \
      --seeds 0 --root "$ROOT/runs" ;;
    grid) sweep --algos bc,pbc,td3bc,iql,qdot --datasets "$DATASETS" --root "$ROOT/runs" ;;
    alpha) sweep --algos qdot --datasets hopper-medium-v5 --grid alpha=1,5,20,100 --root "$ROOT/alpha" ;;
    advw) sweep --algos advw --datasets "${ADVW_DATASETS:-$DATASETS}" --root "$ROOT/runs" ;;
    *) echo "run.sh: PARTS: unknown part '$part' (expected probe, clip, transport, grid, alpha or advw)" >&2; exit 2 ;;
  esac
done
