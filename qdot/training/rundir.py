"""One run, one directory: the only place that knows a run directory's file names and formats.

A run directory holds

* ``config.json``        the resolved run and algorithm configs, dataset facts, commit, machine, command;
* ``metrics.jsonl``      one line per compiled call: losses, W_2^2 estimate, transport distance,
                         advantage statistics, updates per second;
* ``evaluations.jsonl``  one line per evaluation: returns of every episode, mean, normalised score;
* ``checkpoint.msgpack`` agent, sampling key and step, written atomically after every evaluation
                         (:mod:`qdot.training.checkpoint`);
* ``final.json``         the summary of the finished run;
* ``.lock``              held (``flock``) by the process training the run, so that a second
                         ``qdot train`` (or a second sweep) on the same directory is refused instead
                         of truncating the first one's logs (:class:`RunLock`).

Training writes it, :mod:`qdot.training.api` loads it, and the experiments (tables, figures) read
only run directories, all through :class:`RunDir`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Iterable, Optional

from qdot.data.transitions import Preprocessing
from qdot.errors import DataError, QdotError
from qdot.training.checkpoint import CHECKPOINT_NAME
from qdot.training.config import RunConfig

CONFIG, METRICS, EVALUATIONS, FINAL = "config.json", "metrics.jsonl", "evaluations.jsonl", "final.json"
LOCK = ".lock"

try:
    import fcntl
except ImportError:  # not POSIX: no locking
    fcntl = None


class RunLock:
    """An exclusive, non-blocking advisory lock on a run directory's ``.lock`` file, held while one
    process trains the run. The kernel drops it when the process ends, however it ends (a killed run
    leaves no stale lock). The file stays, holding the last holder's pid."""

    def __init__(self, path):
        self.path = Path(path) / LOCK
        self._fd = None

    def acquire(self) -> "RunLock":
        if fcntl is None:
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise DataError(f"{self.path.parent}: another process (pid {holder}) is training this run "
                            f"directory; wait for it to finish or stop it, then `qdot train --resume "
                            f"{self.path.parent}`") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def is_locked(path) -> bool:
    """Whether some process holds the run directory's lock now (it is training the run)."""
    lock_file = Path(path) / LOCK
    if fcntl is None or not lock_file.exists():
        return False
    fd = os.open(lock_file, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def _jsonl_lines(path: Path) -> list[tuple[str, dict]]:
    """(line, record) for every record of a JSONL file. A last line cut short (no newline: a run
    killed while appending) is dropped; any other line that is not a JSON object is a DataError."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: cannot be read: {err}") from None
    lines = text.splitlines()
    out = []
    for i, ln in enumerate(lines):
        if not ln.strip():
            continue
        try:
            rec = json.loads(ln)
        except ValueError as err:
            if i == len(lines) - 1 and not text.endswith("\n"):
                break  # the partial last line of an interrupted append
            raise DataError(f"{path}: line {i + 1}: not valid JSON (expected one JSON object per line, as "
                            f"`qdot train` writes): {err}") from None
        if not isinstance(rec, dict):
            raise DataError(f"{path}: line {i + 1}: expected a JSON object, found {type(rec).__name__}")
        out.append((ln, rec))
    return out


def read_jsonl(path) -> list[dict]:
    """Every record of a JSONL file (none when the file does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    return [rec for _, rec in _jsonl_lines(path)]


def append_jsonl(path, record: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")


def truncate_jsonl(path, max_step: int) -> None:
    """Keep the records with ``step <= max_step`` (atomically)."""
    path = Path(path)
    if not path.exists():
        return
    keep = []
    for i, (ln, rec) in enumerate(_jsonl_lines(path)):
        if not isinstance(rec.get("step"), int):
            raise DataError(f"{path}: record {i + 1}: key 'step' is missing or not an integer")
        if rec["step"] <= max_step:
            keep.append(ln)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(ln + "\n" for ln in keep))
    os.replace(tmp, path)


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def config_from_dict(algo_name: str, d: dict):
    """The algorithm config of config.json's ``agent`` entry (lists back to tuples)."""
    from qdot import agents

    return agents.get(algo_name).config_cls(**_tuples(d))


def run_config_from_dict(d: dict) -> RunConfig:
    d = dict(d)
    d["preprocessing"] = Preprocessing(**d.get("preprocessing", {}))
    return RunConfig(**d)


def _json_object(path: Path, what: str) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: cannot be read (expected {what}): {err}") from None
    except ValueError as err:
        raise DataError(f"{path}: not valid JSON (expected {what} written by `qdot train`): {err}") from None
    if not isinstance(value, dict):
        raise DataError(f"{path}: expected a JSON object ({what}), found {type(value).__name__}")
    return value


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A run directory (see the module docstring); nothing is read until asked."""

    path: Path

    def __init__(self, path):
        object.__setattr__(self, "path", Path(path))

    # ---------------------------------------------------------------- paths
    @property
    def config_path(self) -> Path:
        return self.path / CONFIG

    @property
    def metrics_path(self) -> Path:
        return self.path / METRICS

    @property
    def evaluations_path(self) -> Path:
        return self.path / EVALUATIONS

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT_NAME

    @property
    def final_path(self) -> Path:
        return self.path / FINAL

    def has_config(self) -> bool:
        return self.config_path.exists()

    def has_checkpoint(self) -> bool:
        return self.checkpoint_path.exists()

    def is_finished(self) -> bool:
        return self.final_path.exists()

    def seed_dirs(self) -> list["RunDir"]:
        """The seed runs of a ``--seeds`` folder (``s<seed>/config.json``), in name order."""
        return [RunDir(p.parent) for p in sorted(self.path.glob("s*/config.json"))]

    # ---------------------------------------------------------------- reading
    def config(self) -> dict:
        """config.json's content; a :class:`DataError` names the file when it cannot be read."""
        return _json_object(self.config_path, "a run's config.json")

    def configs(self):
        """(config.json's content, its RunConfig, its algorithm config); a DataError names what is wrong."""
        cfg = self.config()
        try:
            run = run_config_from_dict(cfg["run"])
            agent_config = config_from_dict(cfg["algo"], cfg["agent"])
            data = cfg["data"]
            for key in ("obs_dim", "act_dim"):
                if not isinstance(data[key], int) or data[key] < 1:
                    raise ValueError(f"data.{key} is {data[key]!r}, expected a positive integer")
        except KeyError as err:
            raise DataError(f"{self.config_path}: key {err} is missing (expected a run's config.json written by "
                            f"`qdot train`)") from None
        except (TypeError, ValueError, AttributeError) as err:
            raise DataError(f"{self.config_path}: not a qdot run config ({' '.join(str(err).split())})") from None
        from qdot.training import validate

        try:  # the values too: a hand-edited config is refused as the same options would be
            validate.validate_run(run, run.seed_list())
            validate.validate_agent(agent_config)
        except QdotError as err:
            raise DataError(f"{self.config_path}: {err}") from None
        return cfg, run, agent_config

    def metrics(self) -> list[dict]:
        return read_jsonl(self.metrics_path)

    def evaluations(self) -> list[dict]:
        return read_jsonl(self.evaluations_path)

    def final(self) -> Optional[dict]:
        return _json_object(self.final_path, "a run's final.json") if self.final_path.exists() else None

    # ---------------------------------------------------------------- writing
    def write_config(self, record: dict) -> None:
        self.config_path.write_text(json.dumps(record, indent=2))

    def write_final(self, record: dict) -> None:
        self.final_path.write_text(json.dumps(record, indent=2))

    def append_metrics(self, record: dict) -> None:
        append_jsonl(self.metrics_path, record)

    def append_evaluation(self, record: dict) -> None:
        append_jsonl(self.evaluations_path, record)

    def truncate(self, max_step: int) -> None:
        """Drop the metrics and evaluations after ``max_step`` (a resume from that step redoes them)."""
        truncate_jsonl(self.metrics_path, max_step)
        truncate_jsonl(self.evaluations_path, max_step)


def find_finished(paths: Iterable) -> list[RunDir]:
    """Every finished run (a directory with config.json and final.json) under ``paths``: a path that
    is itself a finished run, else the finished runs below it, in path order."""
    out = []
    for p in map(Path, paths):
        finals = [p / FINAL] if (p / FINAL).exists() else sorted(p.rglob(FINAL))
        out.extend(RunDir(f.parent) for f in finals)
    return out
