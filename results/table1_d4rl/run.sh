#!/usr/bin/env bash
# Issue 28's experiment: Table 1 on the D4RL-matched datasets ({halfcheetah,hopper,walker2d}-
# {medium,medium-replay,medium-expert}-d4rl-v5, `qdot data make ID`), 100k steps, scored on D4RL's
# reference scale (--ref-scale d4rl, the default for these environments, passed explicitly), with
# the locomotion protocol (an evaluation of 10 episodes every 5,000 steps, passed explicitly too),
# through `qdot sweep` (finished runs are skipped, unfinished ones resume). The old 100k table on the
# third-recipe datasets stays in results/table1/.
#
#   CORES=0,1 nohup results/table1_d4rl/run.sh >> results/table1_d4rl/sweep.log 2>&1 &
#   # or the parts side by side, one core each (their run directories are disjoint; a point that
#   # another sweep is training is skipped, qdot.experiments.sweep's run lock):
#   CORES=0 PARTS="tier1a tier1b" nohup results/table1_d4rl/run.sh >> results/table1_d4rl/sweep.log 2>&1 &
#   CORES=1 PARTS="tier4 alpha" nohup results/table1_d4rl/run.sh >> results/table1_d4rl/sweep_1.log 2>&1 &
#   DRY=1 results/table1_d4rl/run.sh    # parse every part's sweep (qdot.cli.dry_parse), run nothing
#
# Parts (PARTS, in this order by default; rough core-hours at the old table's per-run cost):
#   tier1a  BC, 10%BC, TD3+BC, IQL, Q-DOT on walker2d-medium-expert, walker2d-medium, hopper-medium;
#           seeds 0-2 (45 runs, ~7.4 core-h)
#   tier1b  the same algorithms on the other six datasets; seeds 0-2 (90 runs, ~15 core-h)
#   tier2   IQL and Q-DOT, seeds 3 and 4, all nine datasets (36 runs, ~10 core-h)
#   advw    AdvW, all nine, seeds 0-2 (27 runs, ~21 core-h)
#   tier3   CQL (--warmup-steps 0: no behaviour-cloning phase) and DT, all nine, seeds 0-2; two
#           sweeps, as only CQL takes the option (54 runs, ~430 core-h here: ~8 h per run, a GPU's work)
#   tier4   IQL and Q-DOT on hopper-medium for 1,000,000 steps, an evaluation every 10,000 steps,
#           seeds 0-2, into runs_1m/ (6 runs, ~17 core-h)
#   alpha   Q-DOT's alpha ablation (alpha = 1, 5, 20, 100) on hopper-medium, seeds 0-2, into alpha/
#           (12 runs, ~4.4 core-h)
#   rewards TD3+BC on the raw rewards of its own code (--reward-transform none, qdot's default for
#           TD3+BC since 2026-12-24) on the three tier-1a datasets, seeds 0-2, into rewards/: the
#           other side of the TD3+BC column, which trained on IQL's scaled rewards (9 runs, ~2 core-h)
#   peers   d3rlpy's IQL, TD3+BC and CQL (benchmarks/peers/d3rlpy_scores.py, PEER_PY: the peer venv's
#           Python, default .venv-d3rlpy) on the three tier-1a datasets, seed 0, 100k steps, into
#           reference/<algo>-d3rlpy/<dataset>-s0.jsonl; a complete file is skipped, an incomplete one
#           continues from its checkpoint (<out>.ckpt, written after every evaluation: a stopped
#           peer loses at most one interval, bit-identically resumed; a file without one starts
#           again); pinned to CORES' first CPU (IQL / TD3+BC ~1 core-h each here, CQL ~9, so a CQL
#           peer spans sessions; PEER_ALGOS, default "iql td3bc cql", picks which and in what order;
#           PEER_DATASETS (comma-separated, default the three) and PEER_SEEDS (default 0) pick the rest,
#           e.g. PEER_ALGOS=iql PEER_DATASETS=hopper-medium-d4rl-v5 PEER_SEEDS=1,2 for more peer seeds)
#   cqldt   the CQL/DT issue's check against the peer: qdot's CQL and DT (the same run directories as
#           tier3's) and d3rlpy's (the peers' files) on hopper-medium and walker2d-medium-replay,
#           seeds 0-2; seed by seed, each of qdot's runs followed by its peer, so that the pairs land
#           one at a time (24 runs, ~220 core-h here: CQL ~7 h qdot / ~9 h d3rlpy, DT ~10 / ~11 h per
#           run; every piece resumes, so it can go on across sessions; a GPU's work)
#
# Each dataset's row stays on one file: a sweep trains only on the datasets data_pins.py allows here
# (data_pins.json, committed with the runs: the d4rl recipe's medium and expert files differ between
# CPU classes), and says which it skipped and why.
#
# TABLE_ROOT: the folder of runs/, runs_1m/, alpha/, reference/ and data_pins.json (default: this one).
# CORES: comma-separated CPU ids, one pinned single-threaded process each (default 0,1). QDOT_SRC:
# the source tree the runs use (a worktree checked out at a fixed commit, so that edits in progress
# elsewhere never reach a run; default: this checkout). PY: the Python (default: this checkout's
# .venv; PINS_PY: the Python of data_pins.py, default PY). SEEDS: comma-separated seeds replacing every selected part's own (default: 0,1,2, and 3,4
# for tier2), so that two cores can share one part's seeds. ONLY_DATASETS: comma-separated
# datasets; when set, every sweep trains only those of its datasets (e.g. tier2 on tier 1a's rows
# alone; the peers take PEER_DATASETS instead). DRY: when set, each sweep is only parsed.
# The whole script is one brace group, which bash reads to its end before running any of it: a
# running run.sh (they run for days) is then not upset when its file is edited or replaced.
{
set -u
cd "$(dirname "$0")/../.."
ROOT=${TABLE_ROOT:-$PWD/results/table1_d4rl}
CORES=${CORES:-0,1}
SRC=${QDOT_SRC:-$PWD}
PY=${PY:-$PWD/.venv/bin/python}
PINS_PY=${PINS_PY:-$PY}
HERE=$PWD/results/table1_d4rl
PARTS=${PARTS:-tier1a tier1b tier2 advw tier3 tier4 alpha}
PEER_PY=${PEER_PY:-$PWD/.venv-d3rlpy/bin/python}
PEER_ALGOS=${PEER_ALGOS:-iql td3bc cql}
PEER_SEEDS=${PEER_SEEDS:-0}
DATA=${QDOT_DATA_DIR:-$HOME/.qdot/data}/generated
DATASETS=$(for e in halfcheetah hopper walker2d; do for k in medium medium-replay medium-expert; do
  printf '%s,' "$e-$k-d4rl-v5"; done; done | sed 's/,$//')
FIRST=walker2d-medium-expert-d4rl-v5,walker2d-medium-d4rl-v5,hopper-medium-d4rl-v5
REST=halfcheetah-medium-d4rl-v5,halfcheetah-medium-replay-d4rl-v5,halfcheetah-medium-expert-d4rl-v5,hopper-medium-replay-d4rl-v5,hopper-medium-expert-d4rl-v5,walker2d-medium-replay-d4rl-v5
# every run's qdot train options after the sweep's bare `--`: D4RL's scale and 10 episodes per
# evaluation; each part adds its --eval-interval (and CQL its --warmup-steps, and the raw rewards of
# CQL's code: qdot's default since 2026-12-24, given by name for the worktree at 0aaf44d, whose
# default for every algorithm was IQL's scaling)
TRAIN=(--ref-scale d4rl --eval-episodes 10)

# pins DATASETS: the comma-separated datasets of DATASETS that may train here (data_pins.py: each
# dataset's row stays on one file; the d4rl recipe's medium and expert files differ between CPU
# classes); a refused one is named on stderr. A first use pins this machine's file (DRY: pins nothing).
# A missing file is made there (data_pins.py, with QDOT_SRC's maker) with XLA's YNNPACK fusions off, so
# that it comes out with the x86_64-avx2 bytes on an x86_64-avx512 machine too: what `qdot data make
# --portable` (qdot's default since 2026-12-25, after the worktree's commit 0aaf44d) does for its policy
# call alone; the option set process-wide gave the pinned hashes on two avx512 models (docs/datasets.md).
PORTABLE_XLA="--xla_cpu_experimental_ynn_fusion_type="
pins() {
  (cd "$SRC" && XLA_FLAGS="${XLA_FLAGS:+$XLA_FLAGS }$PORTABLE_XLA" PYTHONPATH="$SRC" taskset -c "${CORES%%,*}" \
     "$PINS_PY" "$HERE/data_pins.py" filter "$1" --pins "$ROOT/data_pins.json" ${DRY:+--check-only})
}
# sweep SEEDS STEPS SWEEP_ARGS... [-- TRAIN_ARGS...]: SEEDS is the part's own seeds (the env var
# SEEDS, when set, replaces it); its --datasets are those pins allows (none: the sweep is skipped)
sweep() {
  local seeds=${SEEDS:-$1} steps=$2
  shift 2
  local a=("$@") i ok d
  for i in "${!a[@]}"; do
    if [ "${a[$i]}" = --datasets ]; then
      if [ -n "${ONLY_DATASETS:-}" ]; then
        ok=
        for d in ${a[$((i + 1))]//,/ }; do case ",$ONLY_DATASETS," in *",$d,"*) ok=${ok:+$ok,}$d ;; esac; done
        if [ -z "$ok" ]; then echo "run.sh: sweep of ${a[$((i + 1))]} skipped: not in ONLY_DATASETS"; return; fi
        a[$((i + 1))]=$ok
      fi
      ok=$(pins "${a[$((i + 1))]}") || { FAILED=1; return; }
      if [ -z "$ok" ]; then echo "run.sh: sweep of ${a[$((i + 1))]} skipped: no dataset may train here (data_pins.json)"; return; fi
      a[$((i + 1))]=$ok
      break
    fi
  done
  set -- "${a[@]}"
  local args=(sweep --layout per_core --cores "$CORES" --seeds "$seeds" --steps "$steps" "$@")
  if [ -n "${DRY:-}" ]; then
    (cd "$SRC" && PYTHONPATH="$SRC" "$PY" -c '
import sys
from qdot.cli import dry_parse
from qdot.experiments.sweep import jobs
cfg = dry_parse(sys.argv[1:])
js = jobs(cfg)
done = sum(j.status == "done" for j in js)
print("parsed:", len(js), "runs,", done, "done, under", cfg.root, "; first: qdot", " ".join(js[0].fresh_argv))
' "${args[@]}") || FAILED=1
  else
    (cd "$SRC" && PYTHONPATH="$SRC" "$PY" -m qdot.cli "${args[@]}") || FAILED=1
  fi
}
# peer ALGO DATASET SEED: one d3rlpy run of 100k steps (continued from its checkpoint), unless its
# file already ends at step 100000
peer() {
  local out="$ROOT/reference/$1-d3rlpy/$2-s$3.jsonl" ok
  if [ -f "$out" ] && tail -n 1 "$out" | grep -q '"step": 100000[,}]'; then echo "peer: done $out"; return; fi
  ok=$(pins "$2") || { FAILED=1; return; }
  if [ -z "$ok" ]; then echo "peer: $2 skipped: its row's file is not this machine's (data_pins.json)"; return; fi
  local cmd=(taskset -c "${CORES%%,*}" "$PEER_PY" benchmarks/peers/d3rlpy_scores.py --algo "$1"
             --dataset "$DATA/$2.hdf5" --steps 100000 --seed "$3" --out "$out")
  if [ -n "${DRY:-}" ]; then echo "peer: ${cmd[*]}"; return; fi
  mkdir -p "$(dirname "$out")"
  "${cmd[@]}" || FAILED=1  # resumes from "$out.ckpt" when there is one
}
for part in $PARTS; do  # refuse an unknown part before anything runs
  case $part in tier1a|tier1b|tier2|advw|tier3|tier4|alpha|rewards|peers|cqldt) ;;
    *) echo "run.sh: PARTS: unknown part '$part' (expected tier1a, tier1b, tier2, advw, tier3, tier4, alpha, rewards, peers or cqldt)" >&2; exit 2 ;;
  esac
done
FAILED=0
for part in $PARTS; do
  case $part in
    tier1a) sweep 0,1,2 100000 --algos bc,pbc,td3bc,iql,qdot --datasets "$FIRST" --root "$ROOT/runs" \
      -- "${TRAIN[@]}" --eval-interval 5000 ;;
    # tier1b, tier2 and advw go dataset by dataset (a sweep per dataset), so that each dataset's row
    # is complete before the next one starts
    tier1b) for ds in ${REST//,/ }; do sweep 0,1,2 100000 --algos bc,pbc,td3bc,iql,qdot --datasets "$ds" \
      --root "$ROOT/runs" -- "${TRAIN[@]}" --eval-interval 5000; done ;;
    tier2) for ds in ${DATASETS//,/ }; do sweep 3,4 100000 --algos iql,qdot --datasets "$ds" --root "$ROOT/runs" \
      -- "${TRAIN[@]}" --eval-interval 5000; done ;;
    advw) for ds in ${DATASETS//,/ }; do sweep 0,1,2 100000 --algos advw --datasets "$ds" --root "$ROOT/runs" \
      -- "${TRAIN[@]}" --eval-interval 5000; done ;;
    tier3) sweep 0,1,2 100000 --algos cql --datasets "$DATASETS" --root "$ROOT/runs" \
        -- "${TRAIN[@]}" --eval-interval 5000 --warmup-steps 0 --reward-transform none
      sweep 0,1,2 100000 --algos dt --datasets "$DATASETS" --root "$ROOT/runs" \
        -- "${TRAIN[@]}" --eval-interval 5000 ;;
    tier4) sweep 0,1,2 1000000 --algos iql,qdot --datasets hopper-medium-d4rl-v5 --root "$ROOT/runs_1m" \
      -- "${TRAIN[@]}" --eval-interval 10000 ;;
    alpha) sweep 0,1,2 100000 --algos qdot --datasets hopper-medium-d4rl-v5 --grid alpha=1,5,20,100 \
      --root "$ROOT/alpha" -- "${TRAIN[@]}" --eval-interval 5000 ;;
    rewards) sweep 0,1,2 100000 --algos td3bc --datasets "$FIRST" --root "$ROOT/rewards" \
      -- "${TRAIN[@]}" --eval-interval 5000 --reward-transform none ;;
    peers) for algo in $PEER_ALGOS; do for ds in $(echo "${PEER_DATASETS:-$FIRST}" | tr , ' '); do
        for s in $(echo "$PEER_SEEDS" | tr , ' '); do peer "$algo" "$ds" "$s"; done; done; done ;;
    cqldt) for s in $(echo "${SEEDS:-0,1,2}" | tr , ' '); do
        for ds in hopper-medium-d4rl-v5 walker2d-medium-replay-d4rl-v5; do
          SEEDS=$s sweep "$s" 100000 --algos cql --datasets "$ds" --root "$ROOT/runs" \
            -- "${TRAIN[@]}" --eval-interval 5000 --warmup-steps 0 --reward-transform none
          peer cql "$ds" "$s"
          SEEDS=$s sweep "$s" 100000 --algos dt --datasets "$ds" --root "$ROOT/runs" \
            -- "${TRAIN[@]}" --eval-interval 5000
          peer dt "$ds" "$s"
        done; done ;;
  esac
done
exit $FAILED
}
