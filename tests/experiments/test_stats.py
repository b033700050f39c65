"""rliable statistics of `qdot table` / `qdot plot profile` against values computed by hand on fake
run directories (IQM with scipy's trim_mean, CIs with our own stratified bootstrap, same seed)."""

import json

import numpy as np
import pytest
import scipy.stats

pytest.importorskip("rliable")
from qdot.cli import main  # noqa: E402
from qdot.experiments import plots, stats  # noqa: E402

DATASETS = ["hopper-medium-v5", "hopper-random-v5", "walker2d-medium-v5"]


def _fake_runs(root):
    """qdot, iql, bc x 3 datasets x 3 seeds, plus a 4th iql seed on one dataset (dropped: the
    matrices are rectangular) and a bc-only dataset (dropped: not every algorithm has it)."""
    rng = np.random.default_rng(0)
    scores = {}
    cells = [(a, d, s) for a in ("qdot", "iql", "bc") for d in DATASETS for s in range(3)]
    cells += [("iql", DATASETS[0], 3), ("bc", "halfcheetah-medium-v5", 0)]
    for algo, ds, seed in cells:
        base = {"qdot": 60, "iql": 50, "bc": 40}[algo]
        score = float(np.round(base + rng.normal(0, 15), 2))
        scores[(algo, ds, seed)] = score
        d = root / algo / ds / f"s{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"algo": algo, "run": {"seed": seed},
                                                   "data": {"id": ds, "domain": "locomotion"}}))
        (d / "final.json").write_text(json.dumps({"normalized_score": score, "steps": 1000, "commit": "x"}))
    return scores


def _matrix(scores, algo):
    return np.array([[scores[(algo, d, s)] / 100 for d in DATASETS] for s in range(3)])


def _by_hand(x):
    # IQM and optimality gap pool runs x datasets; the median is over the per-dataset mean scores
    return np.array([scipy.stats.trim_mean(x.ravel(), 0.25), x.mean(), np.median(x.mean(axis=0)),
                     1 - np.minimum(x, 1).mean()])


def _own_bootstrap(x, reps, seed):
    """Resample runs with replacement inside each dataset column; percentile 95% interval."""
    np.random.seed(seed)
    cols = np.arange(x.shape[1])[None, :]
    reps_ = np.array([_by_hand(x[np.random.choice(x.shape[0], x.shape, replace=True), cols]) for _ in range(reps)])
    return np.percentile(reps_, [2.5, 97.5], axis=0)


@pytest.mark.fast
def test_aggregates_and_cis_match_a_hand_computation(tmp_path):
    scores = _fake_runs(tmp_path)
    m = stats.score_matrices([tmp_path])
    assert m["datasets"] == DATASETS and m["runs"] == 3 and m["algos"] == ["bc", "iql", "qdot"]
    summary = stats.compute([tmp_path], reps=300, seed=5)
    for algo in ("qdot", "iql", "bc"):
        x = _matrix(scores, algo)
        np.testing.assert_array_equal(m["scores"][algo], x)
        point, ci = _by_hand(x), _own_bootstrap(x, 300, 5)
        agg = summary["aggregates"][algo]
        for i, k in enumerate(stats.AGGREGATES):
            assert agg[k]["point"] == pytest.approx(point[i], abs=1e-12), (algo, k)
            assert agg[k]["ci_low"] == pytest.approx(ci[0, i], abs=1e-12), (algo, k)
            assert agg[k]["ci_high"] == pytest.approx(ci[1, i], abs=1e-12), (algo, k)
            assert agg[k]["ci_low"] <= agg[k]["point"] <= agg[k]["ci_high"]
    # P(Q-DOT > baseline): per dataset, the fraction of run pairs (i, j) with x_i > y_j (ties 1/2),
    # averaged over datasets
    q = _matrix(scores, "qdot")
    for base in ("iql", "bc"):
        y = _matrix(scores, base)
        by_hand = np.mean([np.mean((q[:, None, t] > y[None, :, t]) + 0.5 * (q[:, None, t] == y[None, :, t]))
                           for t in range(len(DATASETS))])
        poi = summary["probability_of_improvement"][f"qdot>{base}"]
        assert poi["point"] == pytest.approx(by_hand, abs=1e-12)
        assert 0 <= poi["ci_low"] <= poi["point"] <= poi["ci_high"] <= 1
    # reproducible, and independent of the global generator's state
    np.random.seed(123)
    assert stats.compute([tmp_path], reps=300, seed=5) == summary


@pytest.mark.fast
def test_table_and_profile_commands_write_the_statistics(tmp_path, capsys):
    scores = _fake_runs(tmp_path / "runs")
    out = tmp_path / "res" / "table"
    main(["table", str(tmp_path / "runs"), "--out", str(out), "--reps", "200"])
    text = (tmp_path / "res" / "table_rliable.md").read_text()
    summary = json.loads((tmp_path / "res" / "table_rliable.json").read_text())
    iqm = scipy.stats.trim_mean(_matrix(scores, "qdot").ravel(), 0.25)
    assert summary["aggregates"]["qdot"]["iqm"]["point"] == pytest.approx(iqm, abs=1e-12)
    assert f"| Q-DOT | {iqm:.3f} [" in text and "Q-DOT > IQL" in text and "Q-DOT > BC" in text
    assert summary["scale"] == "normalised score / 100" and summary["bootstrap"]["reps"] == 200
    assert (tmp_path / "res" / "table.md").exists()
    png = plots.plot_profile([tmp_path / "runs"], tmp_path / "p.png", reps=100)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    main(["plot", "profile", str(tmp_path / "runs"), "--out", str(tmp_path / "p2.png")])
    assert (tmp_path / "p2.png").stat().st_size > 5000
    taus, prof, _ = stats.performance_profiles([tmp_path / "runs"], reps=50)
    x = _matrix(scores, "iql")
    np.testing.assert_allclose(prof["iql"], [(x > t).mean() for t in taus])
