"""Logging backends of a run: JSONL (always), TensorBoard (tensorboardX) and Weights & Biases.

``qdot train --log jsonl,tensorboard,wandb`` picks them (RunConfig.log). Every backend receives the
same records with the same step:

* every compiled call: the metrics line of ``metrics.jsonl`` (losses, W_2^2 estimate, transport
  distance, advantage statistics, updates/s), as scalars ``train/<name>``;
* every evaluation: ``eval/return`` and ``eval/normalized_score`` of ``evaluations.jsonl``.

Where the files go: TensorBoard event files in ``<workdir>/tensorboard/``; W&B in
``<workdir>/wandb/`` (``wandb.init(dir=...)``), in offline mode unless ``WANDB_MODE`` says otherwise
(project ``$WANDB_PROJECT`` or ``qdot``; the run id is kept in ``<workdir>/wandb/run_id`` so a
resumed run continues the same W&B run).

Resume (``qdot train --resume``) restarts from the last checkpoint at step S; what was logged after
S and before the kill is logged again by the resumed run, with the same values (resume is exact):

* JSONL: lines after S are dropped before training continues, so every step appears once;
* TensorBoard: the resumed writer starts a new event file with ``purge_step = S + 1``; TensorBoard's
  readers (TensorBoard itself, ``EventAccumulator``, tbparse) then discard the earlier files' events
  at steps > S, so every step is read once;
* W&B: a W&B run's step only increases; the resumed process logs into the same run id
  (``resume="allow"``), and W&B drops the records whose step is not above the run's last step.
  Offline, each process writes its own ``offline-run-*`` folder; ``wandb sync`` uploads them in
  order, and the duplicated steps S+1..kill keep the first (identical) values.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Optional, Protocol

from qdot.errors import DataError, require
from qdot.training.rundir import RunDir

BACKENDS = ("jsonl", "tensorboard", "wandb")
#: The evaluation fields sent to TensorBoard and W&B.
EVAL_SCALARS = ("return", "normalized_score")


class Logger(Protocol):
    def log_metrics(self, record: dict) -> None:
        """One metrics line (``record["step"]`` is the step)."""

    def log_evaluation(self, record: dict) -> None:
        """One evaluation record (``record["step"]`` is the step)."""

    def close(self) -> None: ...


def parse_backends(spec: str) -> list[str]:
    names = [s.strip() for s in str(spec or "").split(",") if s.strip()]
    bad = [n for n in names if n not in BACKENDS]
    if bad:
        raise DataError(f"--log {spec}: unknown backend {', '.join(bad)} (expected a comma-separated "
                        f"subset of {', '.join(BACKENDS)})")
    return ["jsonl"] + [n for n in dict.fromkeys(names) if n != "jsonl"]


def check_backends(spec: str) -> None:
    """Refuse an unknown backend, or one whose package is missing, before a run directory is made."""
    for name in parse_backends(spec):
        if name == "tensorboard":
            require("tensorboardX", "logging", "--log tensorboard")
        elif name == "wandb":
            require("wandb", "logging", "--log wandb")


def _scalars(record: dict, prefix: str, keys=None) -> dict:
    out = {}
    for k, v in record.items():
        if k == "step" or (keys is not None and k not in keys):
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[f"{prefix}/{k}"] = float(v)
    return out


class JsonlLogger:
    """metrics.jsonl and evaluations.jsonl, one JSON object per line."""

    def __init__(self, workdir: Path):
        self.workdir = Path(workdir)

    def log_metrics(self, record: dict) -> None:
        RunDir(self.workdir).append_metrics(record)

    def log_evaluation(self, record: dict) -> None:
        RunDir(self.workdir).append_evaluation(record)

    def close(self) -> None:
        pass


class TensorBoardLogger:
    """Event files through tensorboardX in ``<workdir>/tensorboard``."""

    def __init__(self, workdir: Path, start_step: int):
        SummaryWriter = require("tensorboardX", "logging", "--log tensorboard").SummaryWriter
        # purge_step: on resume, readers drop earlier files' events after the checkpoint's step
        self.writer = SummaryWriter(logdir=str(Path(workdir) / "tensorboard"),
                                    purge_step=start_step + 1 if start_step > 0 else None)

    def _write(self, scalars: dict, step: int) -> None:
        for tag, value in scalars.items():
            self.writer.add_scalar(tag, value, global_step=step)
        self.writer.flush()

    def log_metrics(self, record: dict) -> None:
        self._write(_scalars(record, "train"), int(record["step"]))

    def log_evaluation(self, record: dict) -> None:
        self._write(_scalars(record, "eval", EVAL_SCALARS), int(record["step"]))

    def close(self) -> None:
        self.writer.close()


class WandbLogger:
    """A W&B run in ``<workdir>/wandb`` (offline unless WANDB_MODE is set)."""

    def __init__(self, workdir: Path, config: Optional[dict]):
        wandb = require("wandb", "logging", "--log wandb")
        root = Path(workdir) / "wandb"
        root.mkdir(parents=True, exist_ok=True)
        id_path = root / "run_id"
        if not id_path.exists():
            id_path.write_text(uuid.uuid4().hex[:12])
        run_id = id_path.read_text().strip()
        self.run = wandb.init(dir=str(root), id=run_id, resume="allow", config=config or {},
                              project=os.environ.get("WANDB_PROJECT", "qdot"), name=Path(workdir).name,
                              mode=os.environ.get("WANDB_MODE", "offline"), reinit="create_new",
                              settings=wandb.Settings(console="off", quiet=True, silent=True))

    def log_metrics(self, record: dict) -> None:
        self.run.log(_scalars(record, "train"), step=int(record["step"]))

    def log_evaluation(self, record: dict) -> None:
        self.run.log(_scalars(record, "eval", EVAL_SCALARS), step=int(record["step"]))

    def close(self) -> None:
        self.run.finish()


class Loggers:
    """Every chosen backend, fed the same records."""

    def __init__(self, backends: list):
        self.backends = backends

    def log_metrics(self, record: dict) -> None:
        for b in self.backends:
            b.log_metrics(record)

    def log_evaluation(self, record: dict) -> None:
        for b in self.backends:
            b.log_evaluation(record)

    def close(self) -> None:
        for b in self.backends:
            b.close()


def open_loggers(spec: str, workdir, start_step: int = 0, config: Optional[dict] = None) -> Loggers:
    """The backends of ``spec`` (e.g. ``"jsonl,tensorboard"``) for one run directory; ``start_step``
    is the step training continues from (0, or the checkpoint's step on resume)."""
    workdir = Path(workdir)
    out = []
    for name in parse_backends(spec):
        if name == "jsonl":
            out.append(JsonlLogger(workdir))
        elif name == "tensorboard":
            out.append(TensorBoardLogger(workdir, start_step))
        else:
            out.append(WandbLogger(workdir, config))
    return Loggers(out)
