"""benchmarks/gpu.sh, the GPU run of issue 14, passes its dry run on the CPU: the same code with tiny
timings writes a result file with the device named and every requested figure (a reduced selection, so
that the test takes tens of seconds; the full dry run is `DRY_RUN=1 bash benchmarks/gpu.sh`)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_gpu_script_dry_run(tmp_path):
    out = tmp_path / "gpu"
    # PYTHON: the interpreter running the tests (gpu.sh's default, python3, is another one where the
    # virtual environment is not activated)
    env = {**os.environ, "PYTHON": sys.executable, "DRY_RUN": "1", "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
    run = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu.sh"), "--algos", "iql", "--batches", "256",
                          "--ks", "1,2", "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    res = json.loads(out.with_suffix(".json").read_text())
    assert res["dry_run"] is True and res["device"]["platform"] == "cpu" and res["device"]["kind"]
    layouts = [(r["algo"], r["batch"], r["layout"], r["k"]) for r in res["rows"]]
    assert layouts == [("iql", 256, "single", 1), ("iql", 256, "vmap_1", 1), ("iql", 256, "vmap_2", 2)]
    for r in res["rows"]:
        assert r["updates_per_s"] > 0 and r["metrics_finite"]
        assert abs(r["gflop_per_update"] - 0.5675) < 0.01  # IQL at hopper shapes, batch 256
    assert {p["dtype"] for p in res["peak"]} == {"float32", "bfloat16"} and all(p["gflops"] > 0 for p in res["peak"])
    md = out.with_suffix(".md").read_text()
    assert "DRY RUN" in md and "vmap_2" in md
