"""The computation the experiments depend on does not change unnoticed: every agent's parameters
after 200 updates and the bytes of two small generated datasets match ``tests/golden.json``
bit for bit (single-threaded XLA, as the sweeps run)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def hashes():
    env = dict(os.environ, XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    out = subprocess.run([sys.executable, str(HERE / "golden.py")], capture_output=True, text=True, env=env,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["agents", "datasets"])
def test_matches_the_recorded_hashes(hashes, kind):
    golden = json.loads((HERE / "golden.json").read_text())
    changed = {k: (golden[kind].get(k), v) for k, v in hashes[kind].items() if golden[kind].get(k) != v}
    assert not changed, f"{kind} changed bit for bit: {sorted(changed)}; if meant, run tests/golden.py --update"
    assert set(hashes[kind]) == set(golden[kind])
