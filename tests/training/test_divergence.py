"""A run whose losses or parameters become non-finite stops with one `qdot: error:` line naming the
step and the loss, exit status 2, and keeps its last finite checkpoint byte for byte."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import write_d4rl

from qdot.cli import main

QDOT = str(Path(sys.executable).with_name("qdot"))


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.slow
def test_divergence_stops_and_keeps_the_last_finite_checkpoint(tmp_path):
    data = tmp_path / "d.hdf5"
    write_d4rl(data, n=400)
    run = tmp_path / "run"
    main(["train", "--algo", "iql", "--dataset", str(data), "--env-id", "Hopper-v5", "--steps", "100",
          "--eval-interval", "100", "--eval-episodes", "1", "--steps-per-call", "100", "--no-progress",
          "--hidden-dims", "16", "16", "--workdir", str(run)])
    ckpt = run / "checkpoint.msgpack"
    before = _digest(ckpt)
    evals_before = (run / "evaluations.jsonl").read_text()

    # continue the same run for 300 steps with learning rates that blow the networks up
    cfg = json.loads((run / "config.json").read_text())
    cfg["run"]["steps"] = 300
    cfg["agent"]["critic_lr"] = cfg["agent"]["value_lr"] = cfg["agent"]["actor_lr"] = 1e30
    (run / "config.json").write_text(json.dumps(cfg))
    (run / "final.json").unlink()
    proc = subprocess.run([QDOT, "train", "--resume", str(run)], capture_output=True, text=True, timeout=900)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert len(lines) == 1 and lines[0].startswith(f"qdot: error: {run}: training diverged by step 200 ")
    assert "loss '" in lines[0] or "parameters" in lines[0]
    assert f"the last finite checkpoint (step 100) is kept in {ckpt}" in lines[0]
    # the checkpoint on disk is the one from step 100, untouched; no evaluation of NaN parameters
    assert _digest(ckpt) == before
    assert (run / "evaluations.jsonl").read_text() == evals_before
    assert not (run / "final.json").exists()
    import qdot

    r = qdot.load_run(run)
    assert r.step == 100
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(r.agent)
               if np.issubdtype(np.asarray(x).dtype, np.floating))


@pytest.mark.fast
def test_check_chunk_names_the_metric_and_the_parameter(tmp_path):
    from qdot.errors import DivergenceError
    from qdot.training.finite import check_chunk

    good = {"w": np.ones(3, np.float32), "n": np.arange(2)}
    bad = {"w": np.array([1.0, np.inf, 0.0], np.float32), "n": np.arange(2)}
    check_chunk([good], [{"critic_loss": 1.0}], [tmp_path], 200, 100, [100])  # finite: no error
    with pytest.raises(DivergenceError, match=r"diverged by step 200 .*loss 'critic_loss' is nan.*step 100"):
        check_chunk([good], [{"critic_loss": float("nan")}], [tmp_path], 200, 100, [100])
    with pytest.raises(DivergenceError, match=r"parameters \['w'\] became non-finite; no checkpoint"):
        check_chunk([bad], [{"critic_loss": 1.0}], [tmp_path], 100, 100, [None])
