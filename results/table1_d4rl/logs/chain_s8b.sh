# usage: chain_s8b.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs;
# the eighth session, 2026-12-25). The x86_64-avx2 rows' files made on this x86_64-avx512 machine with XLA's
# YNNPACK fusions off (XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=, for `qdot data make` only; they
# come out with the pinned hashes), so that those rows can train here. Core 0: the medium-replay rows'
# tier 2 (skipped where done), hopper-medium-expert's tier 1, tier 2 on the medium-expert rows, then AdvW
# on the medium-replay rows; core 1: tier 2 as core 0, then tier 4's seed 2 (IQL from its checkpoint, then
# Q-DOT), then the alpha ablation. Each part waits for its files in ~/.qdot/data/generated.
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
G=${QDOT_DATA_DIR:-$HOME/.qdot/data}/generated
wait_for() { for f in "$@"; do while [ ! -f "$G/$f.hdf5" ]; do sleep 30; done; done; }
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
HME=hopper-medium-expert-d4rl-v5
HCME=halfcheetah-medium-expert-d4rl-v5
ONLY_DATASETS=$D3 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
if [ "$C" = 0 ]; then
  wait_for $HME
  ONLY_DATASETS=$HME PARTS=tier1b results/table1_d4rl/run.sh
  wait_for $HCME
  ONLY_DATASETS=$HME,$HCME SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
  ONLY_DATASETS=$D3 SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
else
  wait_for hopper-medium-d4rl-v5
  SEEDS=2 PARTS=tier4 results/table1_d4rl/run.sh
  PARTS=alpha results/table1_d4rl/run.sh
fi
