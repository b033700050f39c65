"""d3rlpy's TD3+BC reference scores: ``d3rlpy_scores.py --algo td3bc`` under its earlier name, which
RESULTS.md's commands use.

    .venv-d3rlpy/bin/python benchmarks/peers/d3rlpy_td3bc.py \\
        --dataset ~/.qdot/data/generated/hopper-medium-replay-v5.hdf5 --steps 100000 --seed 0 \\
        --out results/table1/reference/td3bc-d3rlpy/hopper-medium-replay-v5-s0.jsonl
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from d3rlpy_scores import main  # noqa: E402

if __name__ == "__main__":
    main(["--algo", "td3bc", *sys.argv[1:]])
