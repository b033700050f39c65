"""End to end: a generated dataset, the CLI training and evaluating in real MuJoCo, re-evaluation,
the Python API, and a killed run resumed to exactly the uninterrupted result."""

import hashlib
import json
import platform
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import qdot
from qdot.cli import main
from qdot.behaviour.make import make_dataset
from qdot.errors import DataError
from qdot.training.config import RunConfig
from qdot.training.run import train_and_evaluate
from qdot.training.rundir import config_from_dict

pytestmark = pytest.mark.slow

SMALL_NETS = ["--hidden-dims", "64", "64"]


@pytest.fixture(scope="module")
def hopper_random(tmp_path_factory):
    """A small qdot-generated dataset (uniform random actions on Hopper-v5)."""
    return make_dataset("hopper-random-v5", tmp_path_factory.mktemp("data"), seed=0, size=3000)


def test_generated_dataset_is_byte_identical(tmp_path):
    a = make_dataset("hopper-random-v5", tmp_path / "a", seed=3, size=500)
    b = make_dataset("hopper-random-v5", tmp_path / "b", seed=3, size=500)
    c = make_dataset("hopper-random-v5", tmp_path / "c", seed=4, size=500)
    digest = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()
    assert digest(a) == digest(b)
    assert digest(a) != digest(c)


@pytest.mark.parametrize("algo,extra", [("qdot", ["--psi-hidden-dims", "64", "64"]), ("iql", [])])
def test_cli_trains_and_evaluates_in_mujoco(hopper_random, tmp_path, capsys, algo, extra):
    run = tmp_path / "run"
    main(["train", "--algo", algo, "--dataset", str(hopper_random), "--steps", "300", "--seed", "1",
          "--eval-interval", "150", "--eval-episodes", "2", "--steps-per-call", "150",
          "--workdir", str(run), "--no-progress", *SMALL_NETS, *extra])
    out = capsys.readouterr().out
    assert "normalized score" in out
    final = json.loads((run / "final.json").read_text())
    for key in ("normalized_score", "return", "steps", "seed", "algo", "dataset", "qdot_version",
                "commit", "machine", "command"):
        assert key in final
    assert final["steps"] == 300 and final["seed"] == 1 and final["algo"] == algo
    from importlib.metadata import version
    assert final["machine"]["packages"]["mujoco"] == version("mujoco")  # the physics the run saw
    assert final["machine"]["packages"]["jax"] == version("jax")
    from qdot.training.provenance import cpu_class, cpu_model  # whose XLA numerics the run's bits are
    assert final["machine"]["cpu_class"] == cpu_class() and cpu_class().startswith(platform.machine())
    assert final["machine"]["cpu_model"] == cpu_model()
    evals = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [150, 300]
    assert all(len(e["returns"]) == 2 for e in evals)
    assert final["normalized_score"] == evals[-1]["normalized_score"]
    metrics = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in metrics] == [150, 300]
    if algo == "qdot":
        assert {"w2_sq", "transport_dist", "transport_outside_frac", "adv_mean"} <= set(metrics[-1])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"]["hidden_dims"] == [64, 64] and cfg["data"]["env_id"] == "Hopper-v5"

    # re-evaluation of the checkpoint reproduces the last evaluation (same seeds, same policy)
    main(["eval", str(run), "--episodes", "2"])
    line = json.loads(capsys.readouterr().out.splitlines()[0])
    assert line["returns"] == pytest.approx(evals[-1]["returns"])

    # the Python API
    r = qdot.load_run(run)
    obs = np.zeros((4, 11), np.float32)
    assert r.act(obs).shape == (4, 3)
    if algo == "qdot":
        acts = np.full((4, 3), 0.5, np.float32)
        t = r.transport(obs, acts)
        assert t.shape == (4, 3) and np.all(np.isfinite(t))
    else:
        with pytest.raises(DataError, match="runs have no transport map"):  # one qdot: error: line in the CLI
            r.transport(obs, obs[:, :3])


def test_existing_run_is_not_overwritten(hopper_random, tmp_path, capsys):
    args = ["train", "--algo", "iql", "--dataset", str(hopper_random), "--steps", "100",
            "--eval-interval", "100", "--eval-episodes", "1", "--steps-per-call", "100",
            "--workdir", str(tmp_path / "r"), "--no-progress", *SMALL_NETS]
    main(args)
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2 and "--resume" in capsys.readouterr().err


#: The resume test's schedule: short evaluation intervals, so that the killed run reaches its first
#: checkpoint early and the three runs train 400 steps each at most (the kill lands after step 100).
RESUME_STEPS, RESUME_INTERVAL, RESUME_PER_CALL = 400, 100, 50


def _run_config(data, workdir):
    return RunConfig(algo="qdot", dataset=str(data), steps=RESUME_STEPS, eval_interval=RESUME_INTERVAL,
                     eval_episodes=2, steps_per_call=RESUME_PER_CALL, workdir=str(workdir), progress=False)


def test_killed_run_resumes_to_the_uninterrupted_result(hopper_random, tmp_path):
    cfg = config_from_dict("qdot", {"hidden_dims": [64, 64], "psi_hidden_dims": [64, 64]})
    full = tmp_path / "full"
    train_and_evaluate(_run_config(hopper_random, full), cfg)

    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "qdot.cli", "train", "--algo", "qdot", "--dataset", str(hopper_random),
           "--steps", str(RESUME_STEPS), "--eval-interval", str(RESUME_INTERVAL), "--eval-episodes", "2",
           "--steps-per-call", str(RESUME_PER_CALL),
           "--workdir", str(killed), "--no-progress", *SMALL_NETS, "--psi-hidden-dims", "64", "64"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:
        ev = killed / "evaluations.jsonl"
        if (killed / "checkpoint.msgpack").exists() and ev.exists() and ev.read_text().strip():
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "final.json").exists(), "the run finished before it could be killed"
    steps_done = [json.loads(x)["step"] for x in (killed / "evaluations.jsonl").read_text().splitlines()]
    assert steps_done and steps_done[-1] < RESUME_STEPS

    main(["train", "--resume", str(killed)])
    a, b = qdot.load_run(full), qdot.load_run(killed)
    assert a.step == b.step == RESUME_STEPS
    for x, y in zip(jax.tree_util.tree_leaves(a.agent), jax.tree_util.tree_leaves(b.agent)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a.evaluations == b.evaluations
    fa, fb = a.final, b.final
    assert fa["normalized_score"] == fb["normalized_score"] and fa["return"] == fb["return"]
    steps = lambda r: [json.loads(x)["step"] for x in (r.workdir / "metrics.jsonl").read_text().splitlines()]
    assert steps(a) == steps(b) == list(range(RESUME_PER_CALL, RESUME_STEPS + 1, RESUME_PER_CALL))
    assert [e["step"] for e in a.evaluations] == list(range(RESUME_INTERVAL, RESUME_STEPS + 1, RESUME_INTERVAL))


@pytest.mark.slow
def test_a_run_records_its_datas_hash_and_resume_refuses_changed_data(tmp_path, capsys):
    """config.json's data.sha256 is the file's sha256; once the file's bytes change, ``--resume``
    exits 2 with one line naming config.json and the key, and leaves the run directory as it was."""
    from conftest import write_d4rl

    data = tmp_path / "d.hdf5"
    write_d4rl(data, n=300, attrs={"env_id": "Hopper-v5"})
    run = tmp_path / "run"
    main(["train", "--algo", "bc", "--dataset", str(data), "--steps", "20", "--eval-interval", "10",
          "--eval-episodes", "1", "--steps-per-call", "10", "--workdir", str(run), "--no-progress", *SMALL_NETS])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["data"]["sha256"] == hashlib.sha256(data.read_bytes()).hexdigest()
    (run / "final.json").unlink()  # as if killed after its last checkpoint
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    write_d4rl(data, n=300, seed=1, attrs={"env_id": "Hopper-v5"})
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["train", "--resume", str(run)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1, err
    assert str(run / "config.json") in err[0] and "data.sha256" in err[0] and str(data) in err[0]
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


@pytest.mark.parametrize("algo", ["advw", "bc", "pbc", "td3bc", "cql"])
def test_every_baseline_trains_and_evaluates(hopper_random, tmp_path, algo):
    main(["train", "--algo", algo, "--dataset", str(hopper_random), "--steps", "100", "--eval-interval", "100",
          "--eval-episodes", "1", "--steps-per-call", "100", "--workdir", str(tmp_path / algo), "--no-progress",
          *SMALL_NETS])
    final = json.loads((tmp_path / algo / "final.json").read_text())
    assert final["algo"] == algo and final["steps"] == 100 and np.isfinite(final["return"])
    r = qdot.load_run(tmp_path / algo)
    assert r.act(np.zeros((2, 11), np.float32)).shape == (2, 3)


@pytest.mark.parametrize("layout", ["unroll", "vmap"])
def test_seeds_in_one_program_match_single_seed_runs(hopper_random, tmp_path, layout, capsys):
    common = ["--algo", "iql", "--dataset", str(hopper_random), "--steps", "200", "--eval-interval", "100",
              "--eval-episodes", "2", "--steps-per-call", "100", "--no-progress", *SMALL_NETS]
    for seed in (0, 1):
        main(["train", *common, "--seed", str(seed), "--workdir", str(tmp_path / f"single{seed}")])
    main(["train", *common, "--seeds", "0,1", "--seed-layout", layout, "--workdir", str(tmp_path / "multi")])
    assert "mean normalized score over 2 seeds" in capsys.readouterr().out
    for seed in (0, 1):
        one, many = qdot.load_run(tmp_path / f"single{seed}"), qdot.load_run(tmp_path / "multi" / f"s{seed}")
        assert many.final["seed"] == seed and many.config["run"]["seed"] == seed
        pairs = list(zip(jax.tree_util.tree_leaves(one.agent), jax.tree_util.tree_leaves(many.agent)))
        if layout == "unroll":  # bit-identical to the single-seed run
            for x, y in pairs:
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            assert one.evaluations == many.evaluations
        else:  # vectorised: equal to float round-off
            for x, y in pairs:
                np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-3, atol=1e-4)
            assert [e["step"] for e in one.evaluations] == [e["step"] for e in many.evaluations]


def test_a_run_being_trained_is_refused_to_a_second_process(hopper_random, tmp_path, capsys):
    """While one process holds a run directory's lock, a second `qdot train --resume` is refused
    before it touches the files (it would truncate the first one's logs), and a sweep skips the
    point; once the holder is gone (killed, here), the run resumes and finishes."""
    from qdot.experiments import sweep
    from qdot.training.rundir import is_locked

    run = tmp_path / "r"
    main(["train", "--algo", "iql", "--dataset", str(hopper_random), "--steps", "200", "--eval-interval", "100",
          "--eval-episodes", "1", "--steps-per-call", "100", "--workdir", str(run), "--no-progress", *SMALL_NETS])
    (run / "final.json").unlink()
    lines = (run / "metrics.jsonl").read_text().splitlines()
    (run / "metrics.jsonl").write_text("\n".join(lines[:1]) + "\n")  # as if killed after step 100
    holder = subprocess.Popen([sys.executable, "-c", "import sys; from qdot.training.rundir import RunLock; "
                               f"RunLock({str(run)!r}).acquire(); print('held', flush=True); sys.stdin.read()"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert is_locked(run)
        before = {p.name: p.read_bytes() for p in run.iterdir()}
        with pytest.raises(SystemExit) as exc:
            main(["train", "--resume", str(run)])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and f"another process (pid {holder.pid})" in err and str(run) in err
        assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # nothing touched
        job = sweep._job(run, ["train"])
        assert job.status == "running"
        assert sweep.execute(job, None, False) == (0, f"skipped (being trained by another process): {run}")
    finally:
        holder.kill()
        holder.wait()
    assert not is_locked(run) and sweep._job(run, ["train"]).status == "resume"
    main(["train", "--resume", str(run)])
    assert json.loads((run / "final.json").read_text())["steps"] == 200
