# usage: chain_s13.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs,
# git worktree add --detach ../runs 0aaf44d). From 2026-12-25's thirteenth session: the cheap parts first.
# The alpha ablation (12 runs, ~4 core-h) and AdvW's last 22 runs (~15 core-h) together cost a tenth of the
# CQL/DT peer check (~215 core-h), and they complete a figure and the paper's AdvW column (its locomotion
# total, paired with Q-DOT's over 27 pairs). So both cores take them now, sharing each sweep's runs (a run
# the other core is training is skipped), then go back to chain_s12.sh (the peer check; its runs resume
# from their committed checkpoints: qdot CQL hopper-medium s0 at 55k, d3rlpy's at 35k).
#   nohup bash results/table1_d4rl/logs/chain_s13.sh 0 - >> results/table1_d4rl/logs/sN_core0.log 2>&1 &
#   nohup bash results/table1_d4rl/logs/chain_s13.sh 1 - >> results/table1_d4rl/logs/sN_core1.log 2>&1 &
# One brace group: bash reads it whole before running it, so editing this file never upsets a running chain.
{
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
ME=hopper-medium-expert-d4rl-v5,halfcheetah-medium-expert-d4rl-v5,walker2d-medium-expert-d4rl-v5
M=hopper-medium-d4rl-v5,walker2d-medium-d4rl-v5
PARTS=alpha results/table1_d4rl/run.sh
ONLY_DATASETS=$ME SEEDS=0 PARTS=advw results/table1_d4rl/run.sh
ONLY_DATASETS=$ME SEEDS=1,2 PARTS=advw results/table1_d4rl/run.sh
ONLY_DATASETS=$D3,$M SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
exec bash results/table1_d4rl/logs/chain_s12.sh "$C" -
}
