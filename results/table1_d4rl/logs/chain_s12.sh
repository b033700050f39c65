# usage: chain_s12.sh CORE WAITPID   (WAITPID '-': start at once; from /work/main, the worktree at /work/runs,
# git worktree add --detach ../runs 0aaf44d; core 1 needs the peer venv .venv-d3rlpy, docs/contributing.md).
# From 2026-12-25's twelfth session: the CQL/DT issue's peer check (run.sh's cqldt part) split across the two
# cores so that each pair's two runs go on at the same time: core 0 trains qdot's side (CQL, then DT, on
# hopper-medium and walker2d-medium-replay, seed by seed; the same run directories as tier 3's), core 1 the
# d3rlpy side in the same order. Core 0 first finishes AdvW hopper-medium-expert seed 0 (85k of 100k); after the check both go back to chain_s11.sh (AdvW, alpha). Every
# run resumes from its committed checkpoint (a peer from its .ckpt), a finished one is skipped.
#   nohup bash results/table1_d4rl/logs/chain_s12.sh 0 - >> results/table1_d4rl/logs/sN_core0.log 2>&1 &
#   nohup bash results/table1_d4rl/logs/chain_s12.sh 1 - >> results/table1_d4rl/logs/sN_core1.log 2>&1 &
# One brace group: bash reads it whole before running it, so editing this file never upsets a running chain.
{
C=$1; W=$2
cd /work/main
[ "$W" = - ] || while kill -0 "$W" 2>/dev/null; do sleep 20; done
export CORES=$C QDOT_SRC=/work/runs
[ "$C" = 0 ] && ONLY_DATASETS=hopper-medium-expert-d4rl-v5 SEEDS=0 PARTS=advw results/table1_d4rl/run.sh
for s in 0 1 2; do
  for ds in hopper-medium-d4rl-v5 walker2d-medium-replay-d4rl-v5; do
    if [ "$C" = 0 ]; then  # tier 3 on one dataset and seed: qdot's CQL, then its DT
      ONLY_DATASETS=$ds SEEDS=$s PARTS=tier3 results/table1_d4rl/run.sh
    else
      PEER_ALGOS="cql dt" PEER_DATASETS=$ds PEER_SEEDS=$s PARTS=peers results/table1_d4rl/run.sh
    fi
  done
done
exec bash results/table1_d4rl/logs/chain_s11.sh "$C" -
}
