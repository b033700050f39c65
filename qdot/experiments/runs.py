"""Reading run directories (through :class:`qdot.training.rundir.RunDir`): the only input of tables
and figures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdot.data.transitions import resolve_reward_transform
from qdot.errors import DataError
from qdot.training.rundir import RunDir, find_finished


@dataclass
class RunRecord:
    path: Path
    config: dict
    final: dict
    evaluations: list

    @property
    def algo(self) -> str:
        return self.config["algo"]

    @property
    def dataset(self) -> str:
        return self.config["data"]["id"]

    @property
    def domain(self) -> str:
        return self.config["data"]["domain"]

    @property
    def seed(self) -> int:
        return self.config["run"]["seed"]


def find_runs(paths) -> list[RunRecord]:
    """Every finished run (a directory with config.json and final.json) under ``paths``."""
    return [_record(d) for d in find_finished(paths)]


def _record(d: RunDir) -> RunRecord:
    return RunRecord(d.path, d.config(), d.final(), d.evaluations())


def mean_stderr(values) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0


#: Run options that say where and how a run was executed, not what it computes or how it is scored:
#: the runs of one table cell may differ in these, and in the seed, only.
EXECUTION_OPTIONS = frozenset({"seed", "seeds", "workdir", "data_dir", "progress", "log", "steps_per_call",
                               "seed_layout", "eval_workers"})


def setting(r: RunRecord) -> dict:
    """What a run computes and how it is scored: its algorithm config and its run options but the
    execution ones, flattened to ``{"agent.alpha": 5.0, "run.steps": 100000, ...}``. The reward
    transform is the one applied in the run's domain (``auto`` and ``locomotion_scale`` are one
    setting on locomotion data; so are ``cql`` and ``none``)."""
    flat = {}

    def walk(prefix, value):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}", v)
        else:
            flat[prefix] = value

    walk("agent", r.config.get("agent") or {})
    walk("run", {k: v for k, v in (r.config.get("run") or {}).items() if k not in EXECUTION_OPTIONS})
    key = "run.preprocessing.reward_transform"
    if key in flat:
        flat[key] = resolve_reward_transform(flat[key], (r.config.get("data") or {}).get("domain"))
    return flat


def by_cell(runs) -> dict:
    """Runs by (dataset, algorithm) cell, in the order given. A cell is one setting over seeds: it
    refuses two runs of one seed (a sweep's grid points, or a copy) and runs whose settings differ
    (another alpha, another step budget), naming both runs and the first differing key. A key that
    only one of the two records (a config from an older qdot) is not a difference."""
    cells: dict = {}
    for r in runs:
        cell = cells.setdefault((r.dataset, r.algo), [])
        for other in cell:
            if other.seed == r.seed:
                raise DataError(f"{other.path} and {r.path}: both are seed {r.seed} of {r.algo} on {r.dataset} "
                                f"(expected one run per seed in a cell); tabulate a sweep's grid points separately, "
                                f"e.g. one folder per point")
        if cell:
            first, this = setting(cell[0]), setting(r)
            for key in first:
                if key in this and first[key] != this[key]:
                    raise DataError(f"{cell[0].path} and {r.path}: {r.algo} on {r.dataset} with different settings "
                                    f"({key} {first[key]!r} against {this[key]!r}); expected one setting per cell: "
                                    f"tabulate them separately")
        cell.append(r)
    return cells
