"""``qdot sweep``'s own checks (``validate_sweep``) and its clean-up of a run that ``qdot train``
refused: nothing of a refused run stays on disk, and its error line reaches the sweep's log."""

import pytest

from qdot.errors import ConfigError
from qdot.experiments import sweep
from qdot.experiments.sweep import SweepConfig, jobs, validate_sweep

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("change, needle", [
    (dict(seeds="0,x"), "--seeds '0,x'"),
    (dict(seeds=""), "found none"),
    (dict(algos="iql,,bc"), "empty one"),
    (dict(datasets="a,a"), "a appears more than once"),
    (dict(steps=-1), "--steps -1"),
    (dict(layout="vmap"), "--layout vmap"),
    (dict(workers=0), "--workers 0"),
    (dict(cores="0,0"), "0 appears more than once"),
    (dict(cores="0", ray_address="local"), "not with --ray-address"),
    (dict(grid=("alpha=1,",)), "NAME=V1,V2"),
    (dict(grid=("alpha=1,1",)), "value '1' appears more than once"),
    (dict(grid=("alpha=1", "alpha=5")), "axis 'alpha' appears more than once"),
    (dict(grid=("workdir=a",)), "set by the sweep"),
    (dict(train_args=("--steps=5",)), "--steps=5: set by the sweep"),
])
def test_bad_sweeps_are_refused_with_the_option_named(tmp_path, change, needle):
    cfg = SweepConfig(**{"algos": "iql", "datasets": "x", "seeds": "0", "root": str(tmp_path / "r"), "steps": 10,
                         **change})
    with pytest.raises(ConfigError) as err:
        validate_sweep(cfg)
    assert needle in str(err.value)
    assert not (tmp_path / "r").exists()


def test_a_good_sweep_passes_and_names_its_directories(tmp_path):
    cfg = SweepConfig(algos="qdot", datasets="d", seeds="2, 0", grid=("alpha=5,20",), root=str(tmp_path), steps=10)
    validate_sweep(cfg)
    assert sorted(str(j.workdir.relative_to(tmp_path)) for j in jobs(cfg)) == [
        "qdot/d/alpha20/s0", "qdot/d/alpha20/s2", "qdot/d/alpha5/s0", "qdot/d/alpha5/s2"]


def _fake_train(rc, text, writes=()):
    def run(cmd, stdout=None, **kw):
        stdout.write(text)
        stdout.flush()
        wd = cmd[cmd.index("--workdir") + 1] if "--workdir" in cmd else cmd[cmd.index("--resume") + 1]
        for name in writes:
            (sweep.Path(wd) / name).write_text("{}")
        return type("R", (), {"returncode": rc})()
    return run


def test_a_run_refused_by_train_leaves_no_directory(tmp_path, monkeypatch):
    root = tmp_path / "deep" / "root"
    monkeypatch.setattr(sweep.subprocess, "run", _fake_train(2, "warning\nqdot: error: F: key 'rewards': bad\n"))
    logged = []
    todo = jobs(SweepConfig(algos="bc", datasets="x", seeds="0,1", root=str(root)))
    assert sweep._run_local(todo, "all_cores", 1, logged.append) == [2, 2]
    assert not (tmp_path / "deep").exists()  # every folder the sweep made is gone again
    assert logged[0] == f"FAILED (2): {todo[0].workdir}: qdot: error: F: key 'rewards': bad"


def test_a_failed_run_that_wrote_files_is_kept(tmp_path, monkeypatch):
    (tmp_path / "keep").mkdir()
    monkeypatch.setattr(sweep.subprocess, "run", _fake_train(1, "diverged\n", writes=("config.json",)))
    todo = jobs(SweepConfig(algos="bc", datasets="x", seeds="0", root=str(tmp_path / "keep")))
    logged = []
    sweep._run_local(todo, "all_cores", 1, logged.append)
    assert (todo[0].workdir / "config.json").exists() and (todo[0].workdir / "sweep.log").read_text() == "diverged\n"
    assert logged == [f"FAILED (1): {todo[0].workdir}: diverged"]
    # and a run that succeeds is logged as ok, its directory kept
    monkeypatch.setattr(sweep.subprocess, "run", _fake_train(0, "done\n", writes=("final.json",)))
    todo = jobs(SweepConfig(algos="iql", datasets="x", seeds="0", root=str(tmp_path / "keep")))
    sweep._run_local(todo, "all_cores", 1, logged.append)
    assert logged[-1] == f"ok: {todo[0].workdir}" and (todo[0].workdir / "final.json").exists()


def test_dry_run_lists_the_points_and_skips_one_being_trained(tmp_path):
    """run_sweep end to end without training: finished, locked and new points are counted apart,
    and only the new ones are listed."""
    from qdot.experiments.sweep import run_sweep
    from qdot.training.rundir import RunLock

    cfg = SweepConfig(algos="bc", datasets="x", seeds="0,1,2", root=str(tmp_path), steps=10, dry_run=True)
    done, busy = tmp_path / "bc" / "x" / "default" / "s0", tmp_path / "bc" / "x" / "default" / "s1"
    done.mkdir(parents=True)
    (done / "final.json").write_text("{}")
    busy.mkdir(parents=True)
    lines = []
    with RunLock(busy):
        out = run_sweep(cfg, log=lines.append, check=lambda argv: lines.append(("checked", argv[argv.index("--seed") + 1])))
    assert out == {"jobs": 3, "ran": 0, "failed": 0}
    assert ("checked", "2") in lines and ("checked", "1") not in lines
    assert lines[1].startswith("3 runs: 1 done, 1 running elsewhere, 0 to resume, 1 new")
    listed = [x for x in lines if isinstance(x, str) and " train " in x]
    assert len(listed) == 1 and "--seed 2" in listed[0]
