"""`qdot export` (ONNX through jax2onnx, run in onnxruntime; npz with the numpy forward pass), both
matching `run.act` to 1e-5 on dataset observations for each kind of actor (Gaussian mean, TD3+BC's
deterministic actor, AdvW's squashed Gaussian, BC), and `qdot check` on a trained Q-DOT map (passes)
and on a non-convex potential (fails, exit status 1)."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import qdot
from qdot.cli import main
from qdot.data import load_dataset
from qdot.behaviour.make import make_dataset

TINY = ["--hidden-dims", "32", "32"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    data = make_dataset("hopper-random-v5", root / "data", seed=0, size=2000)
    for algo, steps, extra in (("qdot", 400, ["--psi-hidden-dims", "32", "32"]), ("td3bc", 100, []),
                               ("advw", 100, []), ("bc", 100, [])):
        main(["train", "--algo", algo, "--dataset", str(data), "--steps", str(steps), "--eval-interval", str(steps),
              "--eval-episodes", "1", "--steps-per-call", "100", "--workdir", str(root / algo), "--no-progress",
              *TINY, *extra])
    obs = load_dataset(str(data)).transitions.observations[:500]
    return root, np.asarray(obs, np.float32)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["qdot", "td3bc", "advw", "bc"])  # the four actor kinds (IQL acts as Q-DOT)
def test_exported_policies_match_run_act(runs, algo, capsys):
    pytest.importorskip("jax2onnx")
    pytest.importorskip("onnxruntime")
    from qdot.export import numpy_policy, onnx_policy

    root, obs = runs
    expected = qdot.load_run(root / algo).act(obs)
    assert expected.shape == (500, 3) and np.abs(expected).max() > 0.05  # a non-trivial policy
    main(["export", str(root / algo), "--format", "onnx"])
    main(["export", str(root / algo), "--format", "npz", "--out", str(root / f"{algo}.npz")])
    assert "wrote" in capsys.readouterr().out
    got_onnx = onnx_policy(root / algo / "policy.onnx")(obs)
    got_npz = numpy_policy(root / f"{algo}.npz")(obs)
    np.testing.assert_allclose(got_onnx, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(got_npz, expected, rtol=0, atol=1e-5)
    assert got_onnx.dtype == np.float32 and onnx_policy(root / algo / "policy.onnx")(obs[:3]).shape == (3, 3)
    if algo == "td3bc":  # the normalisation is part of the exported forward pass
        z = np.load(root / f"{algo}.npz")
        assert np.abs(z["obs_mean"]).max() > 0 and int(z["n_layers"]) == 3


@pytest.mark.slow
def test_check_passes_on_a_trained_map_and_fails_on_a_nonconvex_potential(runs, capsys, monkeypatch):
    pytest.importorskip("ot")
    from qdot import check

    root, _ = runs
    main(["check", str(root / "qdot"), "--segments", "500", "--hessian-points", "200", "--states", "16"])
    text = capsys.readouterr().out
    report = json.loads((root / "qdot" / "check.json").read_text())
    assert report["passed"] and "certificate: passed" in text
    c = report["checks"]
    assert c["convexity"]["max_relative_violation"] <= 1e-4
    assert c["hessian"]["min_eigenvalue"] > 0
    assert abs(c["ot_optimality"]["max_ratio"] - 1) <= 1e-3
    tr = report["transport"]
    assert 0 < tr["w2_sq"] and tr["mean_dist"] ** 2 <= tr["w2_sq"] + 1e-9  # Jensen
    # the statistics are those of the run's own map
    r = qdot.load_run(root / "qdot")
    ds = load_dataset(r.config["data"]["path"]).transitions
    moved = r.transport(ds.observations, ds.actions)
    np.testing.assert_allclose(tr["w2_sq"], np.mean(np.sum((ds.actions - moved) ** 2, -1)), rtol=1e-4)

    # psi = -1/2 ||a||^2: concave, T(s, a) = -a reverses every pairing
    monkeypatch.setattr(check, "potential", lambda run: (lambda s, a: -0.5 * jnp.sum(a ** 2, -1) + 0.0 * s[..., 0]))
    with pytest.raises(SystemExit) as exc:
        main(["check", str(root / "qdot"), "--segments", "500", "--hessian-points", "200", "--states", "16"])
    assert exc.value.code == 1
    bad = json.loads((root / "qdot" / "check.json").read_text())
    assert not bad["passed"] and "certificate: FAILED" in capsys.readouterr().out
    assert bad["checks"]["hessian"]["min_eigenvalue"] == pytest.approx(-1.0, abs=1e-5)
    assert bad["checks"]["convexity"]["max_relative_violation"] > 0.1
    assert bad["checks"]["ot_optimality"]["max_ratio"] > 2
    monkeypatch.undo()
    with pytest.raises(SystemExit) as exc:  # not a Q-DOT run: qdot's error, status 2
        main(["check", str(root / "td3bc")])
    assert exc.value.code == 2
