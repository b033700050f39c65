# usage: chain_s11.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs,
# git worktree add --detach ../runs 0aaf44d). What is left of issue 28's tiers since 2026-12-25's eleventh
# session, for any x86-64 machine (run.sh makes a missing data file portably, so no part waits for a file).
# As chain_s10.sh, but AdvW starts on the medium-expert rows, one seed across the three rows first (the
# paper's point on AdvW is about those rows), then their other seeds, then the medium-replay and medium rows.
# Core 0: tier 2 (skipped where done), then AdvW; core 1: tier 2, tier 4's seed 2, the alpha ablation, then
# AdvW. Every run resumes from its committed checkpoint, a finished one is skipped and a run another core
# is training is skipped, so the same two commands go on in every later session.
#   nohup bash results/table1_d4rl/logs/chain_s11.sh 0 - >> results/table1_d4rl/logs/sN_core0.log 2>&1 &
#   nohup bash results/table1_d4rl/logs/chain_s11.sh 1 - >> results/table1_d4rl/logs/sN_core1.log 2>&1 &
# One brace group: bash reads it whole before running it, so editing this file never upsets a running chain.
{
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
ME=hopper-medium-expert-d4rl-v5,halfcheetah-medium-expert-d4rl-v5,walker2d-medium-expert-d4rl-v5
M=hopper-medium-d4rl-v5,walker2d-medium-d4rl-v5
ONLY_DATASETS=$D3 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
ONLY_DATASETS=hopper-medium-expert-d4rl-v5 PARTS=tier1b results/table1_d4rl/run.sh
ONLY_DATASETS=hopper-medium-expert-d4rl-v5,halfcheetah-medium-expert-d4rl-v5 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
if [ "$C" = 1 ]; then
  SEEDS=2 PARTS=tier4 results/table1_d4rl/run.sh
  PARTS=alpha results/table1_d4rl/run.sh
fi
ONLY_DATASETS=$ME SEEDS=0 PARTS=advw results/table1_d4rl/run.sh
ONLY_DATASETS=$ME SEEDS=1,2 PARTS=advw results/table1_d4rl/run.sh
ONLY_DATASETS=$D3,$M SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
exit
}
