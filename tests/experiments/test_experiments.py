"""Sweeps (the local pool; a real local Ray instance is in test_option_effects_sweep.py, so that one
Ray start serves both), the results table and the figures."""

import json
from pathlib import Path

import numpy as np
import pytest

from qdot.behaviour.make import make_dataset
from qdot.experiments import plots, table
from qdot.experiments.table import ALGO_NAMES
from qdot.experiments.runs import find_runs
from qdot.experiments.sweep import SweepConfig, jobs, pick_layout, run_sweep
from qdot.errors import QdotError


TRAIN = ("--eval-interval", "100", "--eval-episodes", "1", "--steps-per-call", "50", "--hidden-dims", "32", "32")


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweeps")
    data = make_dataset("hopper-random-v5", root / "data", seed=0, size=2000)
    a = SweepConfig(algos="iql,bc", datasets=str(data), seeds="0,1", root=str(root / "a"), steps=100,
                    train_args=TRAIN, layout="per_core")
    b = SweepConfig(algos="qdot", datasets=str(data), seeds="0", grid=("alpha=5,50",), root=str(root / "b"),
                    steps=100, train_args=TRAIN + ("--psi-hidden-dims", "32", "32"), layout="per_core")
    assert run_sweep(a, log=lambda m: None)["failed"] == 0
    assert run_sweep(b, log=lambda m: None)["failed"] == 0
    return root, a, b


@pytest.mark.slow
def test_sweep_runs_every_point_then_skips_and_resumes(sweeps):
    root, a, b = sweeps
    assert len(find_runs([root / "a"])) == 4 and len(find_runs([root / "b"])) == 2
    assert {j.status for j in jobs(a)} == {"done"}
    assert run_sweep(a, log=lambda m: None)["ran"] == 0
    # an interrupted point (checkpoint, no final.json) is resumed, not restarted
    victim = root / "b" / "qdot" / next(p.name for p in (root / "b" / "qdot").iterdir()) / "alpha50" / "s0"
    before = (victim / "evaluations.jsonl").read_text()
    (victim / "final.json").unlink()
    status = {str(j.workdir): j.status for j in jobs(b)}
    assert status[str(victim)] == "resume"
    assert run_sweep(b, log=lambda m: None) == {"jobs": 2, "ran": 1, "failed": 0, "layout": "per_core"}
    assert (victim / "final.json").exists() and (victim / "evaluations.jsonl").read_text() == before
    cfg = json.loads((victim / "config.json").read_text())
    assert cfg["agent"]["alpha"] == 50.0 and cfg["run"]["seed"] == 0


@pytest.mark.fast
def test_layout_choice_follows_the_benchmark(tmp_path):
    bench = tmp_path / "b.json"
    rows = lambda per, allc: [{"algo": "qdot-icnn", "shape": "hopper", "layout": "per_core x2", "updates_per_s": per},
                              {"algo": "qdot-icnn", "shape": "hopper", "layout": "all_cores", "updates_per_s": allc}]
    bench.write_text(json.dumps({"machine": {"cpus": 2}, "rows": rows(150, 120)}))
    assert pick_layout("auto", 2, bench) == "per_core"
    bench.write_text(json.dumps({"machine": {"cpus": 2}, "rows": rows(100, 120)}))
    assert pick_layout("auto", 2, bench) == "all_cores"
    assert pick_layout("auto", 16, bench) == "per_core"  # measured on another machine: default
    assert pick_layout("all_cores", 2, bench) == "all_cores"


def _by_hand(values):
    """Mean and standard error over seeds, with numpy only (not qdot's mean_stderr)."""
    v = np.asarray(values, dtype=np.float64)
    return v.mean(), (v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0)


def _final_scores(root_dirs):
    """{(dataset, algo): [final scores]} read straight from the final.json files."""
    out = {}
    for root in root_dirs:
        for f in sorted(Path(root).rglob("final.json")):
            fin = json.loads(f.read_text())
            cfg = json.loads((f.parent / "config.json").read_text())
            out.setdefault((cfg["data"]["id"], cfg["algo"]), []).append(fin["normalized_score"])
    return out


@pytest.mark.slow
def test_table_from_run_directories(sweeps, tmp_path):
    root, _, _ = sweeps
    # sweep b's two alpha points are both seed 0 of Q-DOT: one cell cannot hold them, one point can
    with pytest.raises(QdotError, match="both are seed 0 of qdot"):
        table.write_table([root / "a", root / "b"], str(tmp_path / "mixed"))
    assert not list(tmp_path.glob("mixed*"))
    point = next((root / "b" / "qdot").iterdir()) / "alpha5"
    md, tex = table.write_table([root / "a", point], str(tmp_path / "t"))
    lines = md.read_text().splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header.index("BC") < header.index("IQL") < header.index("Q-DOT")
    rows = {r.strip("|").split("|")[0].strip(): [c.strip() for c in r.strip("|").split("|")] for r in lines[2:]
            if r.startswith("|")}
    name = {"bc": "BC", "iql": "IQL", "qdot": "Q-DOT"}
    cells = _final_scores([root / "a", point])
    assert cells and len(cells) == 3
    for (dataset, algo), scores in cells.items():
        m, se = _by_hand(scores)
        assert rows[dataset][header.index(name[algo])].strip("*") == f"{m:.1f} ± {se:.1f}"
    # each row's best mean is bold, and the domain total is the sum of the per-dataset means
    for dataset in {d for d, _ in cells}:
        means = {a: _by_hand(v)[0] for (d, a), v in cells.items() if d == dataset}
        best = max(means, key=means.get)
        assert rows[dataset][header.index(name[best])].startswith("**")
    datasets = {d for d, _ in cells}
    for algo in name:
        if all((d, algo) in cells for d in datasets):
            total = sum(_by_hand(cells[(d, algo)])[0] for d in datasets)
            assert rows["locomotion total"][header.index(name[algo])].strip("*") == f"{total:.1f}"
    assert "\\textbf{" in tex.read_text() and "\\pm" in tex.read_text()


@pytest.mark.slow
def test_figures_plot_the_values_of_the_run_directories(sweeps, tmp_path, monkeypatch):
    """The plotted points are checked against values computed here from the run directories."""
    root, _, _ = sweeps
    figures = []
    real_save = plots._save
    monkeypatch.setattr(plots, "_save", lambda plt, fig, out: (figures.append(fig), real_save(plt, fig, out))[1])

    # curves: one line per algorithm, mean over seeds at every evaluation step
    path = plots.plot_curves([root / "a"], tmp_path / "c.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    evals = {}
    for f in sorted((root / "a").rglob("evaluations.jsonl")):
        cfg = json.loads((f.parent / "config.json").read_text())
        rows = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
        evals.setdefault((cfg["data"]["id"], cfg["algo"]), []).append({e["step"]: e["normalized_score"] for e in rows})
    lines = {(ax.get_title(), ln.get_label().split(" (")[0]): ln for ax in figures[-1].axes for ln in ax.get_lines()}
    assert len(lines) == len(evals)
    titles = [ax.get_title() for ax in figures[-1].axes]
    assert titles == sorted(titles, key=plots.dataset_order)
    for (dataset, algo), curves in evals.items():
        ln = lines[(dataset, ALGO_NAMES.get(algo, algo))]
        steps = sorted(set.intersection(*[set(c) for c in curves]))
        np.testing.assert_array_equal(ln.get_xdata(), steps)
        np.testing.assert_allclose(ln.get_ydata(), [np.mean([c[s] for c in curves]) for s in steps], rtol=1e-12)

    # alpha: mean final score per alpha, on a log axis
    plots.plot_alpha([root / "b"], tmp_path / "a.png")
    by_alpha = {}
    for f in sorted((root / "b").rglob("final.json")):
        cfg = json.loads((f.parent / "config.json").read_text())
        by_alpha.setdefault(float(cfg["agent"]["alpha"]), []).append(json.loads(f.read_text())["normalized_score"])
    ax = figures[-1].axes[0]
    ln = next(x for x in ax.get_lines() if x.get_linestyle() not in ("None", "none", ""))  # not the caps
    alphas = sorted(by_alpha)
    np.testing.assert_allclose(np.asarray(ln.get_xdata(), float), alphas)
    np.testing.assert_allclose(np.asarray(ln.get_ydata(), float), [np.mean(by_alpha[a]) for a in alphas], rtol=1e-12)
    assert ax.get_xscale() == "log"

    # transport: one point per trajectory at (mean ||a - T||, return)
    qrun = next(r.path for r in find_runs([root / "b"]))
    returns, dist, _ = plots.transport_points(qrun)
    assert len(returns) == len(dist) > 10 and np.all(dist >= 0)
    plots.plot_transport(qrun, tmp_path / "t.png")
    offsets = figures[-1].axes[0].collections[0].get_offsets()
    np.testing.assert_allclose(np.asarray(offsets), np.stack([dist, returns], 1), rtol=1e-6)
    assert f"r = {np.corrcoef(dist, returns)[0, 1]:.2f}" in figures[-1].axes[0].get_title()


@pytest.mark.fast
def test_sweep_cli_passes_train_args_after_double_dash_and_pins_cores(tmp_path, capsys, monkeypatch):
    from qdot import cli
    from qdot.experiments import sweep

    cli.main(["sweep", "--algos", "bc", "--datasets", "hopper-random-v5", "--seeds", "3", "--steps", "10",
              "--root", str(tmp_path), "--dry-run", "--", "--eval-interval", "7"])
    out = capsys.readouterr().out
    assert "--seed 3 --steps 10" in out and out.rstrip().splitlines()[-2].endswith("--eval-interval 7")
    # --cores: the per_core pool pins every run to the listed CPU ids only
    seen = []
    monkeypatch.setattr(sweep.subprocess, "run", lambda cmd, **kw: seen.append(cmd) or type("R", (), {"returncode": 0})())
    todo = jobs(SweepConfig(algos="bc,iql", datasets="x", seeds="0,1", root=str(tmp_path / "c")))
    assert sweep._run_local(todo, "per_core", None, lambda m: None, cores="1") == [0] * 4
    assert all(c[:3] == ["taskset", "-c", "1"] for c in seen) and len(seen) == 4


@pytest.mark.fast
def test_table_rows_follow_the_papers_order():
    ds = ["walker2d-medium-expert-v5", "hopper-medium-replay-v5", "hopper-medium-v5", "halfcheetah-medium-v5"]
    assert sorted(ds, key=lambda d: table._row_key(d, "locomotion")) == [
        "halfcheetah-medium-v5", "hopper-medium-v5", "hopper-medium-replay-v5", "walker2d-medium-expert-v5"]


@pytest.mark.fast
def test_dataset_panel_order_follows_the_paper():
    ids = ["hopper-medium-expert-v5", "halfcheetah-medium-v5", "hopper-medium-v5", "hopper-medium-replay-v5",
           "antmaze-umaze-v2", "hopper-expert-v5", "hopper-random-v5"]
    assert sorted(ids, key=plots.dataset_order) == [
        "antmaze-umaze-v2", "halfcheetah-medium-v5", "hopper-random-v5", "hopper-medium-v5",
        "hopper-medium-replay-v5", "hopper-medium-expert-v5", "hopper-expert-v5"]
