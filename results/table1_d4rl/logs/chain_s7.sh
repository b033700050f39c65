# usage: chain_s7.sh CORE WAITPID ADVW_HCM_SEEDS   (WAITPID '-': start at once; from /work/main, the worktree
# at /work/runs; the seventh session of 2026-12-24 ran it as /tmp/chain.sh)
C=$1; W=$2; AS=$3
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
HCM=halfcheetah-medium-d4rl-v5
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
ONLY_DATASETS=$HCM SEEDS=$AS PARTS=advw results/table1_d4rl/run.sh
ONLY_DATASETS=$D3 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
ONLY_DATASETS=$D3 SEEDS=0,1,2 PARTS=advw results/table1_d4rl/run.sh
