# usage: chain_s10.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs,
# git worktree add --detach ../runs 0aaf44d). What is left of issue 28's tiers, for any x86-64 machine since
# 2026-12-25: run.sh makes a missing data file itself with XLA's YNNPACK fusions off (the pinned x86_64-avx2
# bytes on an x86_64-avx512 machine too), so no part waits for a file. Core 0: the medium-replay rows' tier 2
# (skipped where done), hopper-medium-expert's tier 1, tier 2 on the medium-expert rows, then AdvW on the
# medium-replay rows; core 1: tier 2 as core 0, then tier 4's seed 2 (IQL from its checkpoint, then Q-DOT),
# the alpha ablation, then AdvW on the medium-expert and medium rows. Every run resumes from its committed
# checkpoint and a finished one is skipped, so the same command goes on in the next session.
#   nohup bash results/table1_d4rl/logs/chain_s10.sh 0 - >> results/table1_d4rl/logs/sN_core0.log 2>&1 &
#   nohup bash results/table1_d4rl/logs/chain_s10.sh 1 - >> results/table1_d4rl/logs/sN_core1.log 2>&1 &
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
ME=hopper-medium-expert-d4rl-v5,halfcheetah-medium-expert-d4rl-v5,walker2d-medium-expert-d4rl-v5
M=hopper-medium-d4rl-v5,walker2d-medium-d4rl-v5
ONLY_DATASETS=$D3 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
if [ "$C" = 0 ]; then
  ONLY_DATASETS=hopper-medium-expert-d4rl-v5 PARTS=tier1b results/table1_d4rl/run.sh
  ONLY_DATASETS=hopper-medium-expert-d4rl-v5,halfcheetah-medium-expert-d4rl-v5 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
  ONLY_DATASETS=$D3 SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
else
  SEEDS=2 PARTS=tier4 results/table1_d4rl/run.sh
  PARTS=alpha results/table1_d4rl/run.sh
fi
ONLY_DATASETS=$ME,$M SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
