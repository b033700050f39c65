"""Reading run directories (through :class:`qdot.training.rundir.RunDir`): the only input of tables
and figures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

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
