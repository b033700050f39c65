"""``--eval-workers N``: evaluations on CPU worker processes while training goes on
(:mod:`qdot.training.async_eval`). A single seed scores exactly as inline; several vmapped seeds to
round-off; a run killed with evaluations pending keeps the checkpoint of its last evaluated step, with
its evaluations complete up to it, and resumes to exactly the uninterrupted run; a diverging run
writes its pending (finite) steps before it stops."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import write_d4rl

from qdot.cli import main
from qdot.errors import DivergenceError
from qdot.training import finite
from qdot.training.config import RunConfig
from qdot.training.run import preset_config, resume_run, train_seeds

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    p = tmp_path_factory.mktemp("async") / "hopper.hdf5"
    write_d4rl(p, n=300)
    return p


def _argv(data, workdir, *extra):
    return ["train", "--algo", "iql", "--dataset", str(data), "--env-id", "Hopper-v5", "--steps", "40",
            "--eval-interval", "10", "--steps-per-call", "10", "--eval-episodes", "3", "--no-progress",
            "--hidden-dims", "8", "8", "--workdir", str(workdir), *extra]


def _evals(workdir: Path) -> list[dict]:
    return [json.loads(x) for x in (workdir / "evaluations.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def inline(data, tmp_path_factory):
    """The reference: the same single-seed run evaluated in the training process."""
    w = tmp_path_factory.mktemp("inline") / "run"
    main(_argv(data, w))
    return w


def test_one_seed_scores_and_checkpoints_exactly_as_inline(data, inline, tmp_path, capsys):
    w = tmp_path / "run"
    main(_argv(data, w, "--eval-workers", "2"))
    assert (w / "evaluations.jsonl").read_bytes() == (inline / "evaluations.jsonl").read_bytes()
    assert (w / "checkpoint.msgpack").read_bytes() == (inline / "checkpoint.msgpack").read_bytes()
    assert [e["step"] for e in _evals(w)] == [10, 20, 30, 40]
    assert json.loads((w / "config.json").read_text())["run"]["eval_workers"] == 2
    final = json.loads((w / "final.json").read_text())
    assert final["normalized_score"] == _evals(inline)[-1]["normalized_score"]


def test_vmapped_seeds_score_as_inline_to_round_off(data, tmp_path, capsys):
    a, b = tmp_path / "inline", tmp_path / "workers"
    main(_argv(data, a, "--seeds", "0,1", "--seed-layout", "vmap"))
    main(_argv(data, b, "--seeds", "0,1", "--seed-layout", "vmap", "--eval-workers", "1"))
    for s in ("s0", "s1"):
        ea, eb = _evals(a / s), _evals(b / s)
        assert [e["step"] for e in eb] == [10, 20, 30, 40]
        np.testing.assert_allclose([e["returns"] for e in eb], [e["returns"] for e in ea], rtol=1e-4)
    assert _evals(b / "s0")[0]["returns"] != _evals(b / "s1")[0]["returns"]  # each seed its own episodes


def _run_config(data, workdir):
    """The run of _argv(data, workdir, "--eval-workers", "1"), for an in-process call."""
    run = RunConfig(algo="iql", dataset=str(data), env_id="Hopper-v5", steps=40, eval_interval=10,
                    steps_per_call=10, eval_episodes=3, progress=False, workdir=str(workdir), eval_workers=1)
    return run, preset_config("iql", "locomotion", hidden_dims=(8, 8))


def test_a_kill_with_evaluations_pending_resumes_to_the_uninterrupted_run(data, inline, tmp_path, monkeypatch):
    w = tmp_path / "run"
    real = finite.check_chunk

    def killed_at_30(agents, per_seed, workdirs, step, n, last):
        if step == 30:
            raise KeyboardInterrupt
        return real(agents, per_seed, workdirs, step, n, last)

    monkeypatch.setattr(finite, "check_chunk", killed_at_30)
    run, agent = _run_config(data, w)
    with pytest.raises(KeyboardInterrupt):
        train_seeds(run, [0], agent)
    from qdot.training import checkpoint
    from qdot.training.api import load_run

    steps = [e["step"] for e in _evals(w)] if (w / "evaluations.jsonl").exists() else []
    if checkpoint.exists(w):  # the checkpoint is the last evaluated step, never one ahead of it
        assert steps and load_run(w).step == steps[-1]
    else:
        assert steps == []
    assert steps == [10, 20][:len(steps)]
    monkeypatch.setattr(finite, "check_chunk", real)
    resume_run(w)
    assert (w / "evaluations.jsonl").read_bytes() == (inline / "evaluations.jsonl").read_bytes()
    assert (w / "checkpoint.msgpack").read_bytes() == (inline / "checkpoint.msgpack").read_bytes()


def test_divergence_writes_the_pending_steps_first(data, tmp_path, monkeypatch):
    w = tmp_path / "run"
    real = finite.check_chunk

    def diverged_at_30(agents, per_seed, workdirs, step, n, last):
        if step == 30:
            raise DivergenceError(f"diverged; last checkpoint {last[0]}")
        return real(agents, per_seed, workdirs, step, n, last)

    monkeypatch.setattr(finite, "check_chunk", diverged_at_30)
    run, agent = _run_config(data, w)
    with pytest.raises(DivergenceError, match="last checkpoint 20"):
        train_seeds(run, [0], agent)
    assert [e["step"] for e in _evals(w)] == [10, 20]
    from qdot.training.api import load_run

    assert load_run(w).step == 20


def test_a_context_policy_dt_scores_exactly_as_inline(data, tmp_path, capsys):
    """Decision Transformer keeps a context per episode (a StatefulPolicy): the worker's episodes
    carry it as the training process's do."""
    tiny = ["--embed-dim", "16", "--n-layers", "1", "--context-len", "4"]
    a, b = tmp_path / "inline", tmp_path / "workers"
    for w, extra in ((a, []), (b, ["--eval-workers", "1"])):
        argv = _argv(data, w, *tiny, *extra)
        argv[argv.index("iql")] = "dt"
        argv[argv.index("--steps") + 1] = "20"
        i = argv.index("--hidden-dims")
        del argv[i:i + 3]
        main(argv)
    assert (b / "evaluations.jsonl").read_bytes() == (a / "evaluations.jsonl").read_bytes()
    assert [e["step"] for e in _evals(b)] == [10, 20]
