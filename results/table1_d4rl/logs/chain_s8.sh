# usage: chain_s8.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs;
# the eighth session, 2026-12-25). After the medium-replay rows' tier 2 (skipped where done), the CQL/DT
# issue's peer check on walker2d-medium-replay seed 0 (its file is the same on every CPU class): core 0
# trains qdot's CQL then DT (tier3's settings), core 1 d3rlpy's CQL then DT (the peers); then AdvW on the
# medium-replay rows (seeds shared through the sweep's skip).
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
D3=halfcheetah-medium-replay-d4rl-v5,hopper-medium-replay-d4rl-v5,walker2d-medium-replay-d4rl-v5
WMR=walker2d-medium-replay-d4rl-v5
ONLY_DATASETS=$D3 SEEDS=3,4 PARTS=tier2 results/table1_d4rl/run.sh
if [ "$C" = 0 ]; then
  ONLY_DATASETS=$WMR SEEDS=0 PARTS=tier3 results/table1_d4rl/run.sh
else
  PEER_ALGOS="cql dt" PEER_DATASETS=$WMR PEER_SEEDS=0 PARTS=peers results/table1_d4rl/run.sh
fi
ONLY_DATASETS=$D3 SEEDS=$C,2 PARTS=advw results/table1_d4rl/run.sh
