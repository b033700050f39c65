"""Sweeps (local pool and a real local Ray instance), the results table and the figures."""

import json

import numpy as np
import pytest

from qdot.behaviour.make import make_dataset
from qdot.experiments import plots, table
from qdot.experiments.runs import find_runs, mean_stderr
from qdot.experiments.sweep import SweepConfig, jobs, pick_layout, run_sweep

pytestmark = pytest.mark.slow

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


def test_sweep_on_a_local_ray_instance(sweeps, tmp_path):
    ray = pytest.importorskip("ray")
    root, _, _ = sweeps
    data = next(root.glob("data/generated/*.hdf5"))
    cfg = SweepConfig(algos="bc", datasets=str(data), seeds="0,1", root=str(tmp_path / "ray"), steps=50,
                      train_args=("--eval-interval", "50", "--eval-episodes", "1", "--steps-per-call", "50",
                                  "--hidden-dims", "32", "32"), ray_address="local")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = run_sweep(cfg, log=lambda m: None)
    finally:
        ray.shutdown()
    assert out["ran"] == 2 and out["failed"] == 0
    assert sorted(r.seed for r in find_runs([tmp_path / "ray"])) == [0, 1]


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


def test_table_from_run_directories(sweeps, tmp_path):
    root, _, _ = sweeps
    md, tex = table.write_table([root / "a", root / "b"], str(tmp_path / "t"))
    text = md.read_text()
    runs = find_runs([root / "a", root / "b"])
    for algo in ("iql", "bc", "qdot"):
        scores = [r.final["normalized_score"] for r in runs if r.algo == algo]
        m, se = mean_stderr(scores)
        assert f"{m:.1f} ± {se:.1f}" in text
    header = text.splitlines()[0]
    assert header.index("BC") < header.index("IQL") < header.index("Q-DOT")
    assert text.count("**") >= 4  # the best per row and per total in bold
    assert "locomotion total" in text
    assert "\\textbf{" in tex.read_text() and "\\pm" in tex.read_text()


def test_figures_are_written(sweeps, tmp_path):
    root, _, _ = sweeps
    qrun = next(r.path for r in find_runs([root / "b"]))
    returns, dist, _ = plots.transport_points(qrun)
    assert len(returns) == len(dist) > 10 and np.all(dist >= 0)
    for path in (plots.plot_transport(qrun, tmp_path / "t.png"), plots.plot_alpha([root / "b"], tmp_path / "a.png"),
                 plots.plot_curves([root / "a"], tmp_path / "c.png"),
                 plots.plot_transport([r.path for r in find_runs([root / "b"])], tmp_path / "t2.png")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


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


def test_table_rows_follow_the_papers_order():
    ds = ["walker2d-medium-expert-v5", "hopper-medium-replay-v5", "hopper-medium-v5", "halfcheetah-medium-v5"]
    assert sorted(ds, key=lambda d: table._row_key(d, "locomotion")) == [
        "halfcheetah-medium-v5", "hopper-medium-v5", "hopper-medium-replay-v5", "walker2d-medium-expert-v5"]
