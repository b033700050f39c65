"""results/datasets/mean_action.py: the mean action of a squashed Gaussian, and the BC rows it reads."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[2] / "results" / "datasets"))
import mean_action as m  # noqa: E402

sys.path.pop(0)


@pytest.mark.fast
def test_mean_action_is_the_expectation_of_the_squashed_gaussian():
    """Against Gauss-Hermite quadrature of E[tanh(mu + sigma z)]: the sample mean over 200k fixed draws is
    within 4 standard errors; sigma -> 0 gives tanh(mu); mu = 0 gives 0 (tanh is odd, z symmetric); and the
    mean is shrunk towards 0 from tanh(mu) (what makes a clone of a noisy policy weaker than its samples)."""
    import jax
    import jax.numpy as jnp

    mu = jnp.array([[0.5, -1.2, 2.0]])
    log_std = jnp.log(jnp.array([[1.0, 0.3, 1.5]]))
    z = jax.random.normal(jax.random.PRNGKey(0), (200_000, 1, 1))
    got = np.asarray(m.mean_action(mu, log_std, z))[0]
    x, w = np.polynomial.hermite_e.hermegauss(80)  # probabilists' Hermite: weight exp(-x^2 / 2)
    sig = np.exp(np.asarray(log_std))[0]
    exact = np.array([np.sum(w * np.tanh(mu_i + s * x)) / np.sqrt(2 * np.pi) for mu_i, s in zip(np.asarray(mu)[0], sig)])
    se = np.array([np.std(np.tanh(mu_i + s * np.asarray(z).ravel())) / np.sqrt(z.shape[0])
                   for mu_i, s in zip(np.asarray(mu)[0], sig)])
    assert np.all(np.abs(got - exact) < 4 * se), (got, exact, se)
    assert np.all(np.abs(got) < np.abs(np.tanh(np.asarray(mu)[0])))
    assert np.allclose(m.mean_action(mu, jnp.full_like(mu, -30.0), z), jnp.tanh(mu), atol=1e-6)
    assert np.allclose(m.mean_action(jnp.zeros((1, 2)), jnp.zeros((1, 2)), jnp.concatenate([z, -z])), 0.0, atol=1e-6)


def _run(root, seed, scores, finished=True):
    d = root / "bc" / "hopper-medium-d4rl-v5" / "default" / f"s{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"algo": "bc", "run": {"seed": seed},
                                               "data": {"id": "hopper-medium-d4rl-v5", "domain": "locomotion"}}))
    (d / "evaluations.jsonl").write_text("".join(json.dumps({"normalized_score": s}) + "\n" for s in scores))
    if finished:
        (d / "final.json").write_text("{}")


@pytest.mark.fast
def test_bc_scores_and_the_rendered_row(tmp_path):
    """Final and last-three per finished seed (an unfinished one is left out), and the row's means."""
    _run(tmp_path, 0, [10.0, 20.0, 30.0, 40.0])
    _run(tmp_path, 1, [0.0, 5.0, 10.0, 15.0])
    _run(tmp_path, 2, [99.0], finished=False)
    bc = m.bc_scores("hopper-medium-d4rl-v5", tmp_path)
    assert bc == {"s0": {"final": 40.0, "last3": 30.0}, "s1": {"final": 15.0, "last3": 10.0}}
    assert m.bc_scores("walker2d-medium-d4rl-v5", tmp_path) is None
    row = {"policy": {"mean_action": (22.21, 0.33), "deterministic": (22.34, 0.42)}, "data_score": 42.47,
           "d4rl_v2_data": 44.3, "bc": bc}
    text = m.render({"hopper-medium-d4rl-v5": row}, "# h")
    assert "| hopper-medium-d4rl-v5 | 42.5 | 44.3 | 22.2 ± 0.3 | 22.3 ± 0.4 | 20.0 (30.0, 10.0) | 27.5 | 52.9 |" in text


@pytest.mark.fast
def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit) as e:
        m.main(["--episodes", "1"])
    assert e.value.code == 2
