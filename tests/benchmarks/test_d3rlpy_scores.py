"""benchmarks/peers/d3rlpy_scores.py resumes: a run stopped at a checkpoint and continued gives the same
evaluation lines and the same parameters, bit for bit, as one uninterrupted run; a checkpoint of another
command is refused with one line and exit status 2; a complete file trains nothing.

The peer runs in its own virtual environment (``.venv-d3rlpy``: d3rlpy and torch, which qdot's core
does not need), so these tests run only where it exists and are skipped elsewhere (CI included)."""

import io
import json
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PEER_PY = ROOT / ".venv-d3rlpy" / "bin" / "python"
SCRIPT = ROOT / "benchmarks" / "peers" / "d3rlpy_scores.py"

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not PEER_PY.exists(), reason="no peer environment .venv-d3rlpy")]


@pytest.fixture(scope="module")
def hdf5(tmp_path_factory):
    """A small D4RL-layout Hopper file: 4 episodes of 60 random steps, the last two cut by time-outs."""
    rng = np.random.default_rng(0)
    n = 240
    path = tmp_path_factory.mktemp("peer") / "hopper-tiny.hdf5"
    with h5py.File(path, "w") as f:
        f["observations"] = rng.normal(size=(n, 11)).astype(np.float32)
        f["actions"] = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
        f["rewards"] = rng.uniform(0, 3, size=n).astype(np.float32)
        term, tout = np.zeros(n, bool), np.zeros(n, bool)
        term[[59, 119]] = True
        tout[[179, 239]] = True
        f["terminals"], f["timeouts"] = term, tout
        f.attrs["env_id"] = "Hopper-v5"
        f.attrs["ref_min_score"], f.attrs["ref_max_score"] = -20.0, 3000.0
    return path


def run(*args):
    return subprocess.run([str(PEER_PY), str(SCRIPT), *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def evals(path):
    """Each evaluation line without its timing."""
    return [{k: v for k, v in json.loads(ln).items() if k != "eval_s"} for ln in path.read_text().splitlines()[1:]]


def params(*ckpts):
    """Each checkpoint's modules (optimisers included) as flat name -> array, with its (step, grad_step):
    one peer process for all of them (importing torch takes seconds)."""
    code = ("import io, sys, torch, numpy as np\n"
            "out = {}\n"
            "def walk(p, v):\n"
            "    if isinstance(v, torch.Tensor): out[p] = v.detach().cpu().numpy()\n"
            "    elif isinstance(v, dict): [walk(f'{p}/{k}', w) for k, w in v.items()]\n"
            "    elif isinstance(v, (list, tuple)): [walk(f'{p}/{i}', w) for i, w in enumerate(v)]\n"
            "for i, path in enumerate(sys.argv[1:]):\n"
            "    s = torch.load(path, weights_only=False)\n"
            "    walk(f'{i}:', torch.load(io.BytesIO(s['model']), weights_only=False))\n"
            "    print(s['step'], s['grad_step'], file=sys.stderr)\n"
            "buf = io.BytesIO(); np.savez(buf, **out); sys.stdout.buffer.write(buf.getvalue())\n")
    p = subprocess.run([str(PEER_PY), "-c", code, *map(str, ckpts)], capture_output=True)
    assert p.returncode == 0, p.stderr.decode()
    arrays = dict(np.load(io.BytesIO(p.stdout)))
    steps = [ln.split() for ln in p.stderr.decode().splitlines() if ln.strip()][-len(ckpts):]
    return [({k.split(":", 1)[1]: v for k, v in arrays.items() if k.startswith(f"{i}:")}, steps[i])
            for i in range(len(ckpts))]


# td3bc steps its actor every second update (the gradient-step counter), iql decays its actor's rate
# (a scheduler's state); cql (samples from torch's generator) and dt (samples windows and warms up its
# rate) are test_d3rlpy_scores_resume.py's, so that pytest-xdist's two workers share the peer's runs
@pytest.mark.parametrize("algo", ["td3bc", "iql"])
def test_resume_is_bit_identical(algo, hdf5, tmp_path):
    check_resume(algo, hdf5, tmp_path)


def check_resume(algo, hdf5, tmp_path):
    """A run stopped at step 10 and continued equals an uninterrupted one: evaluation lines, parameters
    (optimisers included) and the header, which gains the continuation's provenance."""
    common = ["--algo", algo, "--dataset", hdf5, "--steps", 30, "--eval-interval", 10, "--episodes", 1, "--seed", 3]
    whole, split = tmp_path / "whole.jsonl", tmp_path / "split.jsonl"
    r = run(*common, "--out", whole)
    assert r.returncode == 0, r.stderr
    r = run(*common, "--out", split, "--stop-after", 10)
    assert r.returncode == 0, r.stderr
    assert [e["step"] for e in evals(split)] == [10]
    r = run(*common, "--out", split)  # continues from step 10
    assert r.returncode == 0, r.stderr
    assert evals(split) == evals(whole) and [e["step"] for e in evals(whole)] == [10, 20, 30]
    # the critic's mean Q on the probe and d3rlpy's interval losses (not for DT, which has no critic)
    for e in evals(whole):
        if algo == "dt":
            assert "q_data" not in e and "train_metrics" not in e
        else:
            assert np.isfinite(e["q_data"]) and e["train_metrics"] and all(np.isfinite(list(e["train_metrics"].values())))
            assert "critic_loss" in e["train_metrics"] and not any(k.startswith("time_") for k in e["train_metrics"])
    if algo != "dt":
        assert len({e["q_data"] for e in evals(whole)}) == 3  # the critic moves between evaluations
    (pw, (step_w, grad_w)), (ps, (step_s, grad_s)) = params(Path(str(whole) + ".ckpt"), Path(str(split) + ".ckpt"))
    assert (step_w, grad_w) == (step_s, grad_s) == ("30", "30")
    assert pw.keys() == ps.keys() and len(pw) > 4
    for k in pw:
        np.testing.assert_array_equal(pw[k], ps[k], err_msg=k)
    # the header of the continued file is the first run's, with the continuation's provenance added
    hw, hs = (json.loads(f.read_text().splitlines()[0]) for f in (whole, split))
    resumed = hs.pop("resumed")
    assert [r["step"] for r in resumed] == [10] and "resumed" not in hw
    assert hs["provenance"]["command"].endswith(f"--out {split} --stop-after 10")
    assert resumed[0]["command"].endswith(f"--out {split}") and resumed[0]["machine"]["cpus"] >= 1
    for h in (hw, hs):
        h.pop("provenance")
    assert hs == hw


def test_refusals_and_complete_file(hdf5, tmp_path):
    out = tmp_path / "o.jsonl"
    common = ["--algo", "td3bc", "--dataset", hdf5, "--eval-interval", 10, "--episodes", 1, "--out", out]
    assert run(*common, "--steps", 20, "--stop-after", 10).returncode == 0
    # another seed against this checkpoint: one line, exit 2, the file untouched
    before = out.read_text()
    r = run(*common, "--steps", 20, "--seed", 1)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert r.stderr.strip() == (f"d3rlpy_scores.py: {out}.ckpt: checkpoint key 'seed' is 0, the command's 1 "
                                f"(pass --fresh to start over)")
    assert out.read_text() == before
    # --fresh starts over: one evaluation, of the new seed
    assert run(*common, "--steps", 20, "--seed", 1, "--stop-after", 10, "--fresh").returncode == 0
    assert json.loads(out.read_text().splitlines()[0])["seed"] == 1 and len(evals(out)) == 1
    # a lost evaluation line (the file cut before the checkpoint's step) is refused
    out.write_text(out.read_text().splitlines()[0] + "\n")
    r = run(*common, "--steps", 20, "--seed", 1)
    assert r.returncode == 2 and "expected the 1 evaluations up to the checkpoint's step 10, found 0" in r.stderr
    # bad arguments
    r = run(*common, "--steps", 25)
    assert r.returncode == 2 and "--steps 25 must be a positive multiple of --eval-interval 10" in r.stderr
    r = run(*common, "--steps", 20, "--stop-after", 15)
    assert r.returncode == 2 and "--stop-after 15: expected a multiple of --eval-interval 10 in 1..20" in r.stderr
    r = run("--algo", "iql", "--dataset", tmp_path / "missing.hdf5", "--out", out)
    assert r.returncode == 2 and f"--dataset {tmp_path / 'missing.hdf5'}: no such file" in r.stderr
    # a complete file trains nothing
    done = tmp_path / "done.jsonl"
    assert run(*common[:-1], done, "--steps", 10).returncode == 0
    r = run(*common[:-1], done, "--steps", 10)
    assert r.returncode == 0 and "is at step 10: nothing to train up to 10" in r.stdout


def test_peer_environment_simulates_what_qdot_simulates():
    """benchmarks/peers/env_parity.py: qdot's Python and the peer's (another Gymnasium, d3rlpy's pin) give
    the same observations, rewards and time limits on the locomotion tasks, so the peer is scored on
    qdot's dynamics."""
    import sys

    script = ROOT / "benchmarks" / "peers" / "env_parity.py"
    ours, theirs = (subprocess.run([py, str(script)], capture_output=True, text=True, cwd=ROOT)
                    for py in (sys.executable, str(PEER_PY)))
    assert ours.returncode == 0 and theirs.returncode == 0, ours.stderr + theirs.stderr
    a, b = json.loads(ours.stdout.splitlines()[-1]), json.loads(theirs.stdout.splitlines()[-1])
    assert set(a["envs"]) == {"Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"}
    assert a["envs"] == b["envs"], (a["gymnasium"], b["gymnasium"])
    assert all(v["steps"] > 3 and len(v["sha256"]) == 64 for v in a["envs"].values())
