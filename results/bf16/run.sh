#!/usr/bin/env bash
# Score effect of --matmul-dtype bfloat16 (issue 5's rule for reduced precision): Q-DOT on
# hopper-medium-v5, 3 seeds, the grid's protocol (5k steps, 10 episodes every 1k), alone and with both
# speed options; compare with results/grid/runs/qdot/hopper-medium-v5 (fp32, the paper's step) and
# results/speed_options (fp32, both options). CORES (default 0) pins the runs. Resumable.
set -u
cd "$(dirname "$0")/../.."
.venv/bin/python -m qdot.cli sweep --algos qdot --datasets hopper-medium-v5 --seeds 0,1,2 --steps 5000 \
  --root results/bf16/runs --layout per_core --cores "${CORES:-0}" -- \
  --eval-interval 1000 --matmul-dtype bfloat16
.venv/bin/python -m qdot.cli sweep --algos qdot --datasets hopper-medium-v5 --seeds 0,1,2 --steps 5000 \
  --root results/bf16/runs-speed-options --layout per_core --cores "${CORES:-0}" -- \
  --eval-interval 1000 --matmul-dtype bfloat16 --reuse-transport --advantage-critic target
