"""A training program that does not fit in memory stops with one ``qdot: error:`` line naming the
options that size it, exit status 2, no traceback; a run that had trained nothing leaves no
directory (its parents made for it included), one that had keeps its checkpoint byte for byte."""

import hashlib
import json

import pytest
from conftest import write_d4rl

from qdot.cli import main
from qdot.errors import ResourceError, is_out_of_memory
from qdot.training import run as run_mod


class JaxRuntimeError(RuntimeError):
    """Stands in for jax.errors.JaxRuntimeError (is_out_of_memory tells it by name and message)."""


def _train(data, workdir, *extra):
    return ["train", "--algo", "bc", "--dataset", str(data), "--env-id", "Hopper-v5", "--steps", "10",
            "--eval-interval", "10", "--steps-per-call", "10", "--eval-episodes", "1", "--no-progress",
            "--workdir", str(workdir), *extra]


def _refusal(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert exc.value.code == 2 and "Traceback" not in err
    assert len(lines) == 1 and lines[0].startswith("qdot: error: --algo bc: the training program: out of memory ("), err
    return lines[0]


@pytest.mark.fast
def test_only_xlas_allocation_failure_counts_as_out_of_memory():
    assert is_out_of_memory(JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 9 bytes."))
    assert not is_out_of_memory(JaxRuntimeError("INVALID_ARGUMENT: shapes"))
    assert not is_out_of_memory(MemoryError("RESOURCE_EXHAUSTED"))  # not XLA's


@pytest.mark.slow
def test_a_program_too_large_is_refused_and_leaves_no_directory(tmp_path, capsys):
    """Real XLA: 2 seeds x 2^20 rows x 65,536 units asks for about 550 GB on the first call."""
    data = tmp_path / "d.hdf5"
    write_d4rl(data, n=200)
    top = tmp_path / "new"
    line = _refusal(capsys, _train(data, top / "q", "--seeds", "0,1", "--batch-size", "1048576",
                                   "--hidden-dims", "65536"))
    assert "RESOURCE_EXHAUSTED" in line
    assert line.endswith("expected sizes that fit this machine: lower --batch-size, --hidden-dims or the "
                         "number of --seeds (2)")
    assert not top.exists()  # new/q/s0, new/q/s1 and the parents made for them are gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]


@pytest.mark.slow
def test_a_run_that_trained_keeps_its_checkpoint(tmp_path, capsys, monkeypatch):
    data = tmp_path / "d.hdf5"
    write_d4rl(data, n=200)
    run = tmp_path / "run"
    main(_train(data, run, "--hidden-dims", "8"))
    capsys.readouterr()
    ckpt = run / "checkpoint.msgpack"
    before = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    cfg = json.loads((run / "config.json").read_text())
    cfg["run"]["steps"] = 20
    (run / "config.json").write_text(json.dumps(cfg))
    (run / "final.json").unlink()

    def oom(*args, **kwargs):
        raise JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 123 bytes.\nmore")

    monkeypatch.setattr(run_mod, "_train_locked", oom)
    line = _refusal(capsys, ["train", "--resume", str(run)])
    assert "(RESOURCE_EXHAUSTED: Out of memory allocating 123 bytes.)" in line and "more" not in line
    assert line.endswith(f"lower --batch-size or --hidden-dims; the last checkpoint is kept (qdot train --resume {run})")
    assert hashlib.sha256(ckpt.read_bytes()).hexdigest() == before

    fresh = tmp_path / "fresh" / "run"  # the same failure before any checkpoint: nothing left
    with pytest.raises(ResourceError):
        run_mod.train_and_evaluate(run_mod.RunConfig(algo="bc", dataset=str(data), env_id="Hopper-v5", steps=10,
                                                     eval_interval=10, steps_per_call=10, progress=False,
                                                     workdir=str(fresh)))
    assert not (tmp_path / "fresh").exists()
