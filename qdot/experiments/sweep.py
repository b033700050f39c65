"""Sweeps: a grid of algorithm x dataset x seed x hyperparameter, run locally or on Ray.

Each grid point is one run directory ``<root>/<algo>/<dataset>/<hp>/s<seed>`` trained by the
ordinary ``qdot train`` command in its own process. A finished point (``final.json``) is skipped,
an unfinished one (``checkpoint.msgpack``) is resumed with ``--resume``, so a sweep can be
stopped and restarted at any time. A point whose run directory another process is training (its
lock is held, :class:`qdot.training.rundir.RunLock`) is skipped too, so two sweeps over the same
grid share it instead of training a point twice.

Layouts: ``per_core`` runs one single-threaded XLA process per core (each pinned with taskset);
``all_cores`` runs one process at a time with XLA's own threading. ``auto`` picks the one measured
faster (Q-DOT with an ICNN, hopper shapes) on a machine with this many CPUs, from
``layout_benchmark.json``, shipped inside this package, and ``per_core`` when there is no such
measurement. That file holds the relevant rows of the throughput benchmark, copied by

    python -m qdot.experiments.sweep --write-layout benchmarks/results/throughput.json

(on the 2-core machine: per_core 180 vs all_cores 114 updates/s for Q-DOT, 355 vs 263 for IQL).
``--ray-address`` sends the same commands to a Ray cluster
(one CPU per task).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Optional

from qdot.errors import ConfigError, refuse_file_in_the_way
from qdot.training.rundir import is_locked
from qdot.training.validate import MAX_STEPS, check_int, parse_seeds
from qdot.xla import SINGLE_THREAD_XLA

#: The layout measurement shipped with the package (see the module docstring).
LAYOUT_MEASUREMENT = Path(__file__).resolve().parent / "layout_benchmark.json"


@dataclasses.dataclass
class SweepConfig:
    """A grid of runs."""

    algos: str = "qdot"
    """Comma-separated algorithms."""
    datasets: str = "hopper-random-v5"
    """Comma-separated dataset ids or paths."""
    seeds: str = "0,1,2"
    """Comma-separated seeds."""
    grid: tuple[str, ...] = ()
    """Hyperparameter axes, each NAME=V1,V2 (e.g. alpha=1,5,20); every combination is run."""
    root: str = "runs/sweep"
    """Folder of the sweep's run directories."""
    steps: int = 1_000_000
    """Gradient steps of every run."""
    layout: str = "auto"
    """per_core, all_cores or auto (the faster in the shipped layout measurement)."""
    workers: Optional[int] = None
    """Parallel runs (default: cores for per_core, 1 for all_cores; Ray: cluster CPUs)."""
    cores: Optional[str] = None
    """per_core only: comma-separated CPU ids to pin the runs to (default: all of them), e.g. 1 to
    leave core 0 to another long job."""
    ray_address: Optional[str] = None
    """Run on a Ray cluster at this address ('local' starts one on this machine)."""
    train_args: tuple[str, ...] = ()
    """Extra ``qdot train`` arguments for every run; on the command line, everything after a bare
    ``--``: ``qdot sweep ... -- --eval-episodes 5``."""
    dry_run: bool = False
    """Print the commands without running them."""


@dataclasses.dataclass
class Job:
    workdir: Path
    argv: list[str]
    status: str  # done | running (locked by another process) | resume | new
    fresh_argv: list[str] = dataclasses.field(default_factory=list)  # the command of a fresh run


#: ``qdot train`` options the sweep sets itself for every run; a grid axis or a train argument may not.
OWN_OPTIONS = ("algo", "dataset", "seed", "seeds", "steps", "workdir", "resume")
LAYOUTS = ("auto", "per_core", "all_cores")


def _values(axis: str) -> tuple[str, list[str]]:
    name, _, vals = axis.partition("=")
    name = name.strip().lstrip("-").strip()
    values = [v.strip() for v in vals.split(",")]
    if not name or not vals.strip() or any(not v for v in values):
        raise ConfigError(f"--grid {axis!r}: expected NAME=V1,V2 (a name and comma-separated values)")
    return name.replace("_", "-"), values


def _items(option: str, text: str) -> list[str]:
    items = [x.strip() for x in str(text).split(",")]
    if not any(items) or any(not x for x in items):
        raise ConfigError(f"{option} {text!r}: expected a comma-separated list of names (found an empty one)")
    dup = sorted({x for x in items if items.count(x) > 1})
    if dup:
        raise ConfigError(f"{option} {text!r}: {dup[0]} appears more than once (each writes the same run directories)")
    return items


def validate_sweep(cfg: SweepConfig) -> None:
    """Refuse a bad sweep before any run directory is made: the algorithms, datasets, seeds, steps,
    layout, workers, cores and grid axes. What only ``qdot train`` can judge (an option's name and
    value, a dataset's existence) is checked per run by ``run_sweep``'s ``check``."""
    from qdot import agents

    for algo in _items("--algos", cfg.algos):
        if algo not in agents.ALGORITHMS:
            raise ConfigError(f"--algos {cfg.algos}: unknown algorithm {algo!r} "
                              f"(expected some of {', '.join(agents.ALGORITHMS)})")
    _items("--datasets", cfg.datasets)
    parse_seeds(cfg.seeds)
    check_int("steps", cfg.steps, 1, MAX_STEPS)
    if cfg.layout not in LAYOUTS:
        raise ConfigError(f"--layout {cfg.layout}: expected one of {', '.join(LAYOUTS)}")
    check_int("workers", cfg.workers, 1, optional=True)
    if cfg.cores is not None:
        if cfg.ray_address:
            raise ConfigError("--cores: only for a local per_core sweep (not with --ray-address)")
        try:
            cores = [int(c) for c in _items("--cores", cfg.cores)]
        except ValueError:
            raise ConfigError(f"--cores {cfg.cores!r}: expected comma-separated CPU ids like 0,1") from None
        usable = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
        bad = [c for c in cores if c not in usable]
        if bad:
            raise ConfigError(f"--cores {cfg.cores}: CPU {bad[0]} is not available here "
                              f"(expected ids among {','.join(map(str, usable))})")
    names = []
    for axis in cfg.grid:
        name, values = _values(axis)
        if name.replace("-", "_") in OWN_OPTIONS:
            raise ConfigError(f"--grid {axis!r}: --{name} is set by the sweep itself "
                              f"(use --algos, --datasets, --seeds, --steps or --root)")
        if name in names:
            raise ConfigError(f"--grid {axis!r}: axis {name!r} appears more than once")
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            raise ConfigError(f"--grid {axis!r}: value {dup[0]!r} appears more than once (each writes the same run directories)")
        names.append(name)
    for a in cfg.train_args:
        if a.startswith("--") and a[2:].partition("=")[0].replace("-", "_") in OWN_OPTIONS:
            raise ConfigError(f"train argument {a}: set by the sweep itself "
                              f"(use --algos, --datasets, --seeds, --steps or --root)")
    refuse_file_in_the_way(cfg.root, f"--root {cfg.root}", "a folder for the run directories")


def jobs(cfg: SweepConfig) -> list[Job]:
    axes = [_values(a) for a in cfg.grid]
    out = []
    seeds = [str(s) for s in parse_seeds(cfg.seeds)]
    for algo, dataset, seed in itertools.product(_items("--algos", cfg.algos), _items("--datasets", cfg.datasets), seeds):
        for combo in itertools.product(*[vals for _, vals in axes]) if axes else [()]:
            hp = [(name, v) for (name, _), v in zip(axes, combo)]
            tag = "_".join(f"{n}{v}" for n, v in hp) or "default"
            workdir = Path(cfg.root) / algo / dataset.replace("/", "_") / tag / f"s{seed}"
            argv = ["train", "--algo", algo, "--dataset", dataset, "--seed", seed, "--steps", str(cfg.steps),
                    "--workdir", str(workdir), "--no-progress", *cfg.train_args]
            for n, v in hp:
                argv += [f"--{n}", v]
            out.append(_job(workdir, argv))
    return out


def _job(workdir: Path, fresh_argv: list[str]) -> Job:
    """The point's state on disk now, and the command that continues it."""
    if (workdir / "final.json").exists():
        return Job(workdir, [], "done", fresh_argv)
    if is_locked(workdir):  # another process (another sweep) is training it now
        return Job(workdir, [], "running", fresh_argv)
    if (workdir / "checkpoint.msgpack").exists():
        return Job(workdir, ["train", "--resume", str(workdir)], "resume", fresh_argv)
    return Job(workdir, fresh_argv, "new", fresh_argv)


def refresh(job: Job) -> Job:
    """Look at the point again just before running it: another sweep may have finished it, be
    training it, or have left a checkpoint to resume since this sweep listed its points."""
    return _job(job.workdir, job.fresh_argv)


def pick_layout(requested: str, cpus: int, benchmark: Path = LAYOUT_MEASUREMENT) -> str:
    if requested != "auto":
        return requested
    try:
        res = json.loads(benchmark.read_text())
    except (OSError, ValueError):
        return "per_core"
    if res.get("machine", {}).get("cpus") != cpus:
        return "per_core"
    rows = [r for r in res["rows"] if r["algo"] == "qdot-icnn" and r["shape"] == "hopper"]
    per = [r["updates_per_s"] for r in rows if r["layout"].startswith("per_core")]
    allc = [r["updates_per_s"] for r in rows if r["layout"] == "all_cores"]
    if per and allc:
        return "per_core" if per[0] >= allc[0] else "all_cores"
    return "per_core"


def command(job: Job, core: Optional[int], single_thread: bool) -> tuple[list[str], dict]:
    env = dict(os.environ)
    if single_thread:
        env["XLA_FLAGS"] = SINGLE_THREAD_XLA
    cmd = [sys.executable, "-m", "qdot.cli", *job.argv]
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    return cmd, env


def _mkdir(workdir: Path) -> list[Path]:
    """Make a run directory and its missing parents; return the ones made (deepest first)."""
    made = [p for p in [workdir, *workdir.parents] if not p.exists()]
    workdir.mkdir(parents=True, exist_ok=True)
    return made


def _outcome(workdir: Path, rc: int, made: list[Path]) -> tuple[int, str]:
    """The sweep's exit code and log line for a finished job. A run that ``qdot train`` refused
    before writing anything leaves no directory behind (the folders the sweep made for it are
    removed again), and its error line is quoted here instead of in the removed ``sweep.log``. A
    run refused because another process took its lock first is skipped, not failed."""
    if rc == 0:
        return 0, f"ok: {workdir}"
    if is_locked(workdir):
        return 0, f"skipped (being trained by another process): {workdir}"
    log_file = workdir / "sweep.log"
    last = [ln for ln in log_file.read_text(errors="replace").splitlines() if ln.strip()] if log_file.exists() else []
    msg = f"FAILED ({rc}): {workdir}" + (f": {last[-1].strip()}" if last else "")
    if made and [p.name for p in workdir.iterdir()] == ["sweep.log"]:
        log_file.unlink()
        for p in made:  # deepest first; stop at a folder another run has written into meanwhile
            try:
                p.rmdir()
            except OSError:
                break
    return rc, msg


def execute(job: Job, core: Optional[int], single_thread: bool) -> tuple[int, str]:
    """Run one point as its own ``qdot train`` process (output appended to its ``sweep.log``), after
    looking at it again (:func:`refresh`); returns the exit code and the sweep's log line."""
    job = refresh(job)
    if job.status in ("done", "running"):
        who = "finished" if job.status == "done" else "being trained"
        return 0, f"skipped ({who} by another process): {job.workdir}"
    cmd, env = command(job, core, single_thread)
    made = _mkdir(job.workdir)
    with open(job.workdir / "sweep.log", "a") as f:
        rc = subprocess.run(cmd, env=env, stdout=f, stderr=subprocess.STDOUT).returncode
    return _outcome(job.workdir, rc, made)


def _run_local(todo: list[Job], layout: str, workers: Optional[int], log, cores: Optional[str] = None) -> list[int]:
    ids = [int(c) for c in cores.split(",")] if cores else list(range(os.cpu_count() or 1))
    n = workers or (len(ids) if layout == "per_core" else 1)
    free = list(range(n))

    def one(job: Job) -> int:
        slot = free.pop(0)
        try:
            rc, line = execute(job, ids[slot % len(ids)] if layout == "per_core" else None, layout == "per_core")
            log(line)
            return rc
        finally:
            free.append(slot)

    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(one, todo))


def check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """``--ray-address`` is ``local``, ``auto``, or ``[ray://]HOST:PORT`` where something answers
    within ``timeout_s`` (``ray.init`` would retry an unreachable head for minutes). Run only when the
    sweep starts, after every other check (the docs' dry parse never connects)."""
    if address in ("local", "auto"):
        return
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--ray-address {address}: expected HOST:PORT (or ray://HOST:PORT), auto or local")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise ConfigError(f"--ray-address {address}: nothing answers there within {timeout_s:g} s "
                          f"({type(err).__name__}: {err}); expected a running Ray cluster's head "
                          f"(ray start --head prints its address), auto or local") from None


def _run_ray(todo: list[Job], address: str, log) -> list[int]:
    from qdot.errors import require
    from qdot.training.provenance import niceness

    ray = require("ray", "experiments", "a sweep on Ray (--ray-address)")

    check_ray_address(address)
    if address == "local" and niceness() is not None:
        # Ray's workers (and so the runs they start) run at nice 15 unless told; a local sweep keeps
        # this process's priority, as the local pool does
        os.environ.setdefault("RAY_worker_niceness", str(niceness()))
    try:
        ray.init(address=None if address == "local" else address, ignore_reinit_error=True,
                 include_dashboard=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise ConfigError(f"--ray-address {address}: cannot join a Ray cluster there "
                          f"({type(err).__name__}: {str(err).strip().splitlines()[0] if str(err).strip() else ''}); "
                          f"expected a running cluster's head (ray start --head), auto or local") from None
    run_job = ray.remote(num_cpus=1)(lambda job: execute(job, None, True))
    codes = []
    for rc, line in ray.get([run_job.remote(j) for j in todo]):
        log(line)
        codes.append(rc)
    return codes


def run_sweep(cfg: SweepConfig, log=print, check=None) -> dict:
    """Run the sweep's unfinished points. ``check(argv)``, when given, is called on every new run's
    ``qdot train`` arguments before anything runs, and raises to refuse the whole sweep (``qdot
    sweep`` passes the train parser, so a bad grid value or train argument is refused up front)."""
    validate_sweep(cfg)
    all_jobs = jobs(cfg)
    if check is not None:
        for j in all_jobs:
            if j.status == "new":
                check(j.argv[1:])
    todo = [j for j in all_jobs if j.status in ("resume", "new")]
    layout = pick_layout(cfg.layout, os.cpu_count() or 1)
    log(f"{len(all_jobs)} runs: {sum(j.status == 'done' for j in all_jobs)} done, "
        f"{sum(j.status == 'running' for j in all_jobs)} running elsewhere, "
        f"{sum(j.status == 'resume' for j in all_jobs)} to resume, {sum(j.status == 'new' for j in all_jobs)} new; "
        f"{'ray ' + cfg.ray_address if cfg.ray_address else 'layout ' + layout}")
    if cfg.dry_run:
        for j in todo:
            log(" ".join(command(j, None, False)[0]))
        return {"jobs": len(all_jobs), "ran": 0, "failed": 0}
    codes = _run_ray(todo, cfg.ray_address, log) if cfg.ray_address else _run_local(todo, layout, cfg.workers, log, cfg.cores)
    return {"jobs": len(all_jobs), "ran": len(todo), "failed": sum(c != 0 for c in codes), "layout": layout}


def write_layout_measurement(benchmark, out: Path = LAYOUT_MEASUREMENT) -> Path:
    """Copy the machine and the Q-DOT (ICNN) / IQL hopper rows of a throughput benchmark's JSON into
    ``out`` (what ``--layout auto`` reads)."""
    res = json.loads(Path(benchmark).read_text())
    rows = [{k: r[k] for k in ("algo", "shape", "layout", "updates_per_s")} for r in res["rows"]
            if r["algo"] in ("qdot-icnn", "iql") and r["shape"] == "hopper"
            and (r["layout"].startswith("per_core") or r["layout"] == "all_cores")]
    keep = {"machine": {"cpus": res["machine"]["cpus"]}, "commit": res.get("commit"), "rows": rows}
    Path(out).write_text(json.dumps(keep, indent=2) + "\n")
    return Path(out)


def main(argv=None) -> None:
    """``python -m qdot.experiments.sweep --write-layout BENCHMARK_JSON``; sweeps themselves run
    through ``qdot sweep``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m qdot.experiments.sweep", description=main.__doc__)
    ap.add_argument("--write-layout", required=True, metavar="BENCHMARK_JSON",
                    help="the throughput benchmark's results JSON")
    a = ap.parse_args(argv)
    print(write_layout_measurement(a.write_layout))


if __name__ == "__main__":
    main()
