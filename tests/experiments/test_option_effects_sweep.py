"""Options of `qdot sweep` and `qdot table` that the other tests would also pass if the option were
silently ignored: here each test fails unless the option changes what happens.

* ``--layout per_core``: every run's process gets the single-threaded XLA flags (``all_cores`` not);
* ``--ray-address``: the sweep runs on Ray, with the local pool disabled;
* ``qdot table --no-rliable`` writes no rliable files; ``--bootstrap-seed`` is recorded and moves
  the confidence intervals (not the point estimates).
"""

import json

import numpy as np
import pytest
from conftest import write_d4rl

from qdot.cli import main
from qdot.experiments import sweep
from qdot.experiments.runs import find_runs
from qdot.experiments.sweep import SweepConfig
from qdot.xla import SINGLE_THREAD_XLA


def _fake_subprocess(monkeypatch) -> list:
    """subprocess.run of the sweep replaced: records (command, env) and succeeds."""
    seen = []

    def run(cmd, env=None, **kw):
        seen.append((cmd, env))
        return type("R", (), {"returncode": 0})()

    monkeypatch.setattr(sweep.subprocess, "run", run)
    return seen


@pytest.mark.fast
@pytest.mark.parametrize("layout", ["per_core", "all_cores"])
def test_per_core_layout_runs_every_process_single_threaded(tmp_path, monkeypatch, layout):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
    seen = _fake_subprocess(monkeypatch)
    cfg = SweepConfig(algos="bc,iql", datasets="x", seeds="0,1", root=str(tmp_path), steps=10, layout=layout,
                      workers=2)
    out = sweep.run_sweep(cfg, log=lambda m: None)
    assert out == {"jobs": 4, "ran": 4, "failed": 0, "layout": layout}
    assert len(seen) == 4
    for cmd, env in seen:
        assert env is not None and cmd[cmd.index("-m") + 1:cmd.index("-m") + 3] == ["qdot.cli", "train"]
        if layout == "per_core":  # one single-threaded XLA process per core, pinned with taskset
            assert env["XLA_FLAGS"] == SINGLE_THREAD_XLA
            assert cmd[:2] == ["taskset", "-c"]
        else:  # XLA's own threading: the parent's environment, no pinning
            assert env["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true"
            assert "taskset" not in cmd


@pytest.mark.slow
def test_ray_address_runs_the_sweep_on_ray_not_the_local_pool(tmp_path, monkeypatch, capsys):
    """`qdot sweep --ray-address local` on a real local Ray instance, with the local pool made to fail:
    the two tiny runs (seeds 0 and 1) can only finish through Ray, as two Ray tasks. They keep the
    sweep's priority (Ray's workers run at nice 15 unless told)."""
    ray = pytest.importorskip("ray")
    data = tmp_path / "d.hdf5"
    write_d4rl(data, n=200)

    def no_local_pool(*args, **kwargs):
        raise AssertionError("the local pool ran although --ray-address was given")

    monkeypatch.setattr(sweep, "_run_local", no_local_pool)
    monkeypatch.setattr(sweep, "ThreadPoolExecutor", no_local_pool)
    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    try:  # the sweep starts the local instance
        main(["sweep", "--algos", "bc", "--datasets", str(data), "--seeds", "0,1", "--steps", "10",
              "--root", str(tmp_path / "ray"), "--ray-address", "local", "--",
              "--env-id", "Hopper-v5", "--eval-interval", "10", "--eval-episodes", "1", "--steps-per-call", "10",
              "--hidden-dims", "8", "8"])
    finally:
        ray.shutdown()
    lines = capsys.readouterr().out.splitlines()
    assert any(ln.endswith("ray local") for ln in lines), lines
    out = json.loads(lines[-1])
    assert (out["jobs"], out["ran"], out["failed"]) == (2, 2, 0)
    runs = find_runs([tmp_path / "ray"])
    assert sorted(r.seed for r in runs) == [0, 1] and all(r.final["steps"] == 10 for r in runs)
    from qdot.training.provenance import niceness
    assert [r.final["machine"]["niceness"] for r in runs] == [niceness()] * 2  # not Ray's 15


def _fake_runs(root):
    """qdot and iql x 2 datasets x 4 seeds of made-up final scores (the layout of tests/experiments/test_stats.py)."""
    rng = np.random.default_rng(1)
    for algo, base in (("qdot", 60), ("iql", 50)):
        for ds in ("hopper-medium-v5", "walker2d-medium-v5"):
            for seed in range(4):
                d = root / algo / ds / f"s{seed}"
                d.mkdir(parents=True)
                (d / "config.json").write_text(json.dumps({"algo": algo, "run": {"seed": seed},
                                                           "data": {"id": ds, "domain": "locomotion"}}))
                (d / "final.json").write_text(json.dumps({"normalized_score": float(base + rng.normal(0, 20)),
                                                          "steps": 1000, "commit": "x"}))


@pytest.mark.fast
def test_table_no_rliable_writes_no_statistics(tmp_path, capsys):
    pytest.importorskip("rliable")  # so that the statistics would be written without the option
    _fake_runs(tmp_path / "runs")
    main(["table", str(tmp_path / "runs"), "--out", str(tmp_path / "with" / "table"), "--reps", "20"])
    assert {p.name for p in (tmp_path / "with").iterdir()} == {"table.md", "table.tex", "table_rliable.md",
                                                               "table_rliable.json"}
    capsys.readouterr()
    main(["table", str(tmp_path / "runs"), "--out", str(tmp_path / "without" / "table"), "--reps", "20",
          "--no-rliable"])
    assert {p.name for p in (tmp_path / "without").iterdir()} == {"table.md", "table.tex"}
    assert (tmp_path / "without" / "table.md").read_text() == (tmp_path / "with" / "table.md").read_text()
    out = capsys.readouterr().out
    assert out.count("wrote ") == 1 and "table_rliable" not in out


@pytest.mark.fast
def test_table_bootstrap_seed_is_recorded_and_moves_the_cis(tmp_path):
    pytest.importorskip("rliable")
    _fake_runs(tmp_path / "runs")
    summaries = {}
    for seed in (0, 7):
        out = tmp_path / f"seed{seed}" / "table"
        main(["table", str(tmp_path / "runs"), "--out", str(out), "--reps", "50", "--bootstrap-seed", str(seed)])
        summaries[seed] = json.loads(out.with_name("table_rliable.json").read_text())
        assert summaries[seed]["bootstrap"]["seed"] == seed and summaries[seed]["bootstrap"]["reps"] == 50
        assert f"seed {seed}" in out.with_name("table_rliable.md").read_text()
    a, b = summaries[0]["aggregates"], summaries[7]["aggregates"]
    moved = 0
    for algo in ("qdot", "iql"):
        for k in ("iqm", "mean", "median", "optimality_gap"):
            assert a[algo][k]["point"] == b[algo][k]["point"]  # the data's, whatever the seed
            moved += (a[algo][k]["ci_low"], a[algo][k]["ci_high"]) != (b[algo][k]["ci_low"], b[algo][k]["ci_high"])
    assert moved >= 6, moved
    poi = "qdot>iql"
    assert summaries[0]["probability_of_improvement"][poi] != summaries[7]["probability_of_improvement"][poi]
    # the same seed again gives the same intervals
    again = tmp_path / "again" / "table"
    main(["table", str(tmp_path / "runs"), "--out", str(again), "--reps", "50", "--bootstrap-seed", "7"])
    assert json.loads(again.with_name("table_rliable.json").read_text())["aggregates"] == b


@pytest.mark.fast
def test_write_layout_copies_the_benchmark_rows_that_auto_reads(tmp_path, capsys):
    """``python -m qdot.experiments.sweep --write-layout B`` keeps the machine and the Q-DOT/IQL hopper
    rows of the per-core and one-process layouts; ``--layout auto`` then follows them. The shipped
    file is exactly what it makes of the committed benchmark."""
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    shipped = sweep.write_layout_measurement(repo / "benchmarks" / "results" / "throughput.json", tmp_path / "s.json")
    assert json.loads(shipped.read_text()) == json.loads(sweep.LAYOUT_MEASUREMENT.read_text())

    def row(algo, layout, ups, shape="hopper"):
        return {"algo": algo, "shape": shape, "layout": layout, "updates_per_s": ups, "gflop": 1.0}

    bench = tmp_path / "b.json"
    bench.write_text(json.dumps({"machine": {"cpus": 2, "cpu": "x"}, "commit": "abc", "rows": [
        row("qdot-icnn", "per_core x2", 90.0), row("qdot-icnn", "all_cores", 120.0), row("qdot-icnn", "vmap_2", 500.0),
        row("qdot-icnn", "all_cores", 900.0, shape="halfcheetah"), row("bc", "all_cores", 1000.0),
        row("iql", "per_core x2", 300.0)]}))
    out = sweep.write_layout_measurement(bench, tmp_path / "l.json")
    got = json.loads(out.read_text())
    assert got["machine"] == {"cpus": 2} and got["commit"] == "abc"
    assert [(r["algo"], r["layout"], r["updates_per_s"]) for r in got["rows"]] == [
        ("qdot-icnn", "per_core x2", 90.0), ("qdot-icnn", "all_cores", 120.0), ("iql", "per_core x2", 300.0)]
    assert sweep.pick_layout("auto", 2, out) == "all_cores"
    assert sweep.pick_layout("auto", 4, out) == "per_core"  # measured on another machine
