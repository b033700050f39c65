"""Reading run directories: the only input of tables and figures."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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
    out = []
    for p in map(Path, paths):
        finals = [p / "final.json"] if (p / "final.json").exists() else sorted(p.rglob("final.json"))
        for f in finals:
            d = f.parent
            evals = [json.loads(x) for x in (d / "evaluations.jsonl").read_text().splitlines() if x.strip()] \
                if (d / "evaluations.jsonl").exists() else []
            out.append(RunRecord(d, json.loads((d / "config.json").read_text()), json.loads(f.read_text()), evals))
    return out


def mean_stderr(values) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
