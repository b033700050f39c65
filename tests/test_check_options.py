"""`qdot check`'s options take effect: each tolerance is the threshold its check is judged by (and
decides pass / fail and the exit status), and the sizes (--segments, --hessian-points, --states,
--actions) are recorded and set how many points each check evaluates.

The run is a Q-DOT run directory at step 0 (config.json and checkpoint written by qdot's own
training functions, no update compiled); the threshold tests replace its potential psi with
quadratics whose checks are known exactly."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import write_d4rl

from qdot import check
from qdot.cli import main

pytestmark = pytest.mark.fast
pytest.importorskip("ot")

LOOSE = ["--convexity-tol", "1", "--ot-tol", "10"]


@pytest.fixture(scope="module")
def qdot_run(tmp_path_factory):
    from qdot.training import checkpoint
    from qdot.training.config import RunConfig
    from qdot.training.rundir import config_from_dict
    from qdot.training.run import _make_run_state, _prepare_workdir, open_dataset, training_transitions
    from qdot import agents

    root = tmp_path_factory.mktemp("check")
    write_d4rl(root / "d.hdf5", n=400)
    run = RunConfig(algo="qdot", dataset=str(root / "d.hdf5"), env_id="Hopper-v5", steps=10,
                    workdir=str(root / "run"), progress=False)
    dataset = open_dataset(run)
    run = run.resolved(dataset.domain)
    agent_config = config_from_dict("qdot", {"hidden_dims": [16, 16], "psi_hidden_dims": [16, 16]})
    state = _make_run_state(run, agent_config, dataset,
                            training_transitions(agents.get("qdot"), agent_config, dataset))
    workdir = _prepare_workdir(run, agent_config, dataset, False, None)
    checkpoint.save(workdir, state)
    return workdir, dataset.transitions


def _check(run, *options) -> tuple[int, dict]:
    """``qdot check RUN OPTIONS``: (exit status, check.json)."""
    try:
        main(["check", str(run), *options])
        code = 0
    except SystemExit as exc:
        code = exc.code
    return code, json.loads((run / "check.json").read_text())


def _quadratic(monkeypatch, coef):
    """psi(s, a) = 1/2 sum_i coef_i a_i^2 (s ignored): Hessian diag(coef), T(s, a) = coef * a."""
    c = jnp.asarray(coef, jnp.float32)
    monkeypatch.setattr(check, "potential", lambda run: (lambda s, a: 0.5 * jnp.sum(c * a ** 2, -1) + 0.0 * s[..., 0]))


def test_sizes_and_tolerances_are_recorded_and_used(qdot_run, monkeypatch):
    """Odd sizes and tolerances, none a default: each is in report["config"], each tolerance is its
    check's threshold, and the sizes are the numbers of segments, Hessians and exact-OT problems."""
    import ot

    run, _ = qdot_run
    batches, hessians, emd_calls = [], [], []
    real_potential, real_eig, real_emd2 = check.potential, np.linalg.eigvalsh, ot.emd2

    def spied_potential(r):
        psi = real_potential(r)  # the run's own (initial) ICNN

        def spy(s, a):
            batches.append(int(a.shape[0]))  # traced shapes: the batch each call evaluates
            return psi(s, a)
        return spy

    def eig(m):
        hessians.append(np.shape(m))
        return real_eig(m)

    def emd2(*args, **kwargs):
        emd_calls.append(np.shape(args[2]))
        return real_emd2(*args, **kwargs)

    monkeypatch.setattr(check, "potential", spied_potential)
    monkeypatch.setattr(np.linalg, "eigvalsh", eig)
    monkeypatch.setattr(ot, "emd2", emd2)
    opts = {"segments": 37, "hessian_points": 23, "states": 5, "actions": 6, "convexity_tol": 0.25,
            "hessian_tol": 0.125, "ot_tol": 0.0625, "max_outside_frac": 0.375, "sample": 300, "seed": 3}
    assert all(getattr(check.CheckConfig(), k) != v for k, v in opts.items())  # none is the default
    _, report = _check(run, *[x for k, v in opts.items() for x in (f"--{k.replace('_', '-')}", str(v))])
    assert {k: report["config"][k] for k in opts} == opts
    c = report["checks"]
    assert c["convexity"]["threshold"] == 0.25
    assert c["hessian"]["threshold"] == -0.125
    assert c["ot_optimality"]["threshold"] == 1.0625
    assert c["action_box"]["threshold"] == 0.375
    assert report["transport"]["transitions"] == 300  # --sample
    assert 37 in batches and 2000 not in batches  # --segments: psi on (37, act_dim) segment points
    assert hessians == [(23, 3, 3)]  # --hessian-points: 23 Hessians of psi in a (act_dim 3)
    assert emd_calls == [(6, 6)] * 5  # --states: 5 exact-OT problems of --actions 6 actions each


def test_hessian_tol_decides_the_hessian_check(qdot_run, monkeypatch):
    """psi = 1/2 (-0.02 a_0^2 + a_1^2 + a_2^2): smallest relative eigenvalue -0.02. It fails the default
    --hessian-tol (1e-4) and passes --hessian-tol 0.05, which turns the exit status from 1 to 0."""
    run, _ = qdot_run
    _quadratic(monkeypatch, [-0.02, 1.0, 1.0])
    code, report = _check(run, *LOOSE, "--segments", "200", "--hessian-points", "50", "--states", "4")
    h = report["checks"]["hessian"]
    assert h["min_relative_eigenvalue"] == pytest.approx(-0.02, rel=1e-4)
    assert not h["passed"] and h["threshold"] == -1e-4
    assert code == 1 and not report["passed"]
    assert all(c["passed"] for k, c in report["checks"].items() if k != "hessian")  # only the Hessian fails

    code, report = _check(run, *LOOSE, "--segments", "200", "--hessian-points", "50", "--states", "4",
                          "--hessian-tol", "0.05")
    assert report["checks"]["hessian"]["passed"] and report["checks"]["hessian"]["threshold"] == -0.05
    assert code == 0 and report["passed"]


def test_max_outside_frac_decides_the_action_box_check(qdot_run, monkeypatch):
    """T(s, a) = 1.2 a (psi = 0.6 |a|^2, convex, its pairing optimal) leaves the box wherever some
    |a_i| > 1/1.2: a fraction in (0, 0.5) of the dataset's uniform actions. The default
    --max-outside-frac 0.5 passes it; --max-outside-frac 0 fails it, exit status 1."""
    run, transitions = qdot_run
    _quadratic(monkeypatch, [1.2, 1.2, 1.2])
    expected = float(np.mean(np.any(np.abs(1.2 * np.asarray(transitions.actions, np.float32)) > 1, -1)))
    assert 0.1 < expected < 0.5
    code, report = _check(run, "--segments", "200", "--hessian-points", "50", "--states", "4")
    box = report["checks"]["action_box"]
    assert box["outside_frac"] == pytest.approx(expected, abs=1e-12) and box["passed"]
    assert code == 0 and report["passed"]

    code, report = _check(run, "--segments", "200", "--hessian-points", "50", "--states", "4",
                          "--max-outside-frac", "0")
    box = report["checks"]["action_box"]
    assert not box["passed"] and box["threshold"] == 0.0 and box["outside_frac"] == pytest.approx(expected)
    assert code == 1 and not report["passed"]
    assert all(c["passed"] for k, c in report["checks"].items() if k != "action_box")
