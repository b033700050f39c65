"""One run, one directory: ``train_and_evaluate(run_config, agent_config)`` and ``load_run(dir)``.

A run directory holds

* ``config.json``       the resolved run and algorithm configs, dataset facts, commit, machine, command;
* ``metrics.jsonl``     one line per compiled call: losses, W_2^2 estimate, transport distance,
                        advantage statistics, updates per second;
* ``evaluations.jsonl`` one line per evaluation: returns of every episode, mean, normalised score;
* ``checkpoint.msgpack`` agent, sampling key and step, written atomically after every evaluation;
* ``final.json``        the summary of the finished run.

``train_and_evaluate(..., resume=True)`` continues from the checkpoint. Chunk boundaries depend only
on the step, every random draw comes from keys stored in the checkpoint and evaluation seeds are
fixed, so a resumed run ends with exactly the parameters and scores of an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from qdot import agents
from qdot._version import __version__
from qdot.data import registry
from qdot.data.loader import Dataset, action_bounds, load_dataset
from qdot.data.transitions import Preprocessing
from qdot.errors import DataError
from qdot.training import checkpoint, evaluation, loggers, loop
from qdot.training.config import RunConfig
from qdot.errors import ConfigError
from qdot.training import finite, validate

#: Offset folded into the seed for the minibatch-sampling key (separate from init keys).
SAMPLING_KEY_SALT = 1


def preset_config(algo_name: str, domain: str, **overrides):
    algo = agents.get(algo_name)
    return dataclasses.replace(algo.Config(), **{**algo.PRESETS.get(domain, {}), **overrides})


def resolve_agent_config(algo_name: str, config, total_steps: int):
    """Settings that depend on the run's length (AdvW's warm-up), fixed before config.json is written."""
    algo = agents.get(algo_name)
    return algo.resolve_config(config, total_steps) if hasattr(algo, "resolve_config") else config


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def config_from_dict(algo_name: str, d: dict):
    return agents.get(algo_name).Config(**_tuples(d))


def run_config_from_dict(d: dict) -> RunConfig:
    d = dict(d)
    d["preprocessing"] = Preprocessing(**d.get("preprocessing", {}))
    return RunConfig(**d)


def provenance(command: Optional[str] = None) -> dict:
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
        dirty = bool(subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "unknown", False
    return {
        "qdot_version": __version__,
        "commit": commit + ("-dirty" if dirty else ""),
        "command": command or " ".join(sys.argv),
        "machine": {"host": platform.node(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "jax_backend": jax.default_backend(),
                    "devices": [str(d) for d in jax.devices()], "jax": jax.__version__},
    }


def dataset_normalized_return(dataset: Dataset) -> Optional[float]:
    """The mean normalised return of the dataset's own trajectories (what its behaviour policy scored)."""
    t = dataset.transitions
    returns = [float(np.sum(dataset.raw_rewards[s:e])) for s, e in t.trajectory_bounds()]
    norm = dataset.normalize(returns) if returns else None
    return None if norm is None else float(np.mean(norm))


def open_dataset(run: RunConfig) -> Dataset:
    """Load the run's dataset. A generated dataset must exist already: ``qdot train`` makes a missing
    one first (:func:`qdot.behaviour.make.ensure_dataset`)."""
    return load_dataset(run.dataset, run.preprocessing, run.data_dir, run.env_id)


def _append(path: Path, record: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")


def _truncate_jsonl(path: Path, max_step: int) -> None:
    if not path.exists():
        return
    keep = [ln for ln in path.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= max_step]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(ln + "\n" for ln in keep))
    os.replace(tmp, path)


class _Progress:
    """A rich progress bar with steps/s, the ETA and the latest score (silent when disabled)."""

    def __init__(self, enabled: bool, total: int, start: int, label: str):
        self.bar = None
        if enabled:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[sps]} steps/s"), TimeRemainingColumn(),
                                TextColumn("score {task.fields[score]}"))
            self.bar.start()
            self.task = self.bar.add_task(label, total=total, completed=start, sps="-", score="-")

    def update(self, step: int, sps: float, score=None):
        if self.bar is not None:
            fields = {"sps": f"{sps:.0f}"}
            if score is not None:
                fields["score"] = f"{score:.1f}"
            self.bar.update(self.task, completed=step, **fields)

    def close(self):
        if self.bar is not None:
            self.bar.stop()


def training_transitions(algo, agent_config, dataset: Dataset):
    """The transitions an algorithm trains on (10%BC keeps its best trajectories only)."""
    if hasattr(algo, "select_transitions"):
        return algo.select_transitions(dataset.transitions, dataset.raw_rewards, agent_config)
    return dataset.transitions


def _make_run_state(run: RunConfig, agent_config, dataset: Dataset, transitions):
    algo = agents.get(run.algo)
    agent = algo.create(agent_config, transitions.obs_dim, transitions.act_dim, run.seed, run.steps)
    if hasattr(algo, "fit_data"):
        agent = algo.fit_data(agent, transitions)
    key = jax.random.fold_in(jax.random.PRNGKey(run.seed), SAMPLING_KEY_SALT)
    return {"agent": agent, "key": key, "step": np.int64(0)}


def _check_workdir(run: RunConfig, resume: bool) -> None:
    """Refuse a workdir that is (or lies under) a file, or that already holds a run, creating nothing."""
    workdir = Path(run.workdir)
    for p in (workdir, *workdir.parents):
        if p.exists():
            if not p.is_dir():
                raise ConfigError(f"--workdir {workdir}: {p} is a file (expected a directory, or a path "
                                  f"that does not exist yet)")
            break
    if not resume and checkpoint.exists(workdir):
        raise DataError(f"{workdir}: already holds a run; continue it with `qdot train --resume {workdir}` "
                        f"or choose another --workdir")


def _prepare_workdir(run: RunConfig, agent_config, dataset: Dataset, resume: bool, command) -> Path:
    workdir = Path(run.workdir)
    _check_workdir(run, resume)
    try:
        workdir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--workdir {workdir}: cannot be created: {err}") from None
    cfg_path = workdir / "config.json"
    if not cfg_path.exists():
        record = {
            "algo": run.algo, "dataset": run.dataset, "run": dataclasses.asdict(run),
            "agent": dataclasses.asdict(agent_config),
            "data": {"id": dataset.id, "path": str(dataset.path), "env_id": dataset.env_id,
                     "domain": dataset.domain, "ref_min": dataset.ref_min, "ref_max": dataset.ref_max,
                     "transitions": len(dataset.transitions), "obs_dim": dataset.transitions.obs_dim,
                     "act_dim": dataset.transitions.act_dim},
            **provenance(command),
        }
        cfg_path.write_text(json.dumps(record, indent=2))
    return workdir


def seed_runs(run: RunConfig, seeds: list[int]) -> list[RunConfig]:
    """One run config per seed; with several seeds an explicit workdir becomes their parent folder."""
    if len(seeds) == 1:
        return [dataclasses.replace(run, seed=seeds[0], seeds=None)]
    return [dataclasses.replace(run, seed=s, seeds=None,
                                workdir=None if run.workdir is None else f"{run.workdir}/s{s}")
            for s in seeds]


def train_and_evaluate(run: RunConfig, agent_config=None, resume: bool = False,
                       command: Optional[str] = None) -> dict:
    """Train ``run.algo`` on ``run.dataset``, evaluating and checkpointing; returns final.json's content."""
    return train_seeds(run, [run.seed], agent_config, resume, command)[0]


def train_seeds(run: RunConfig, seeds: list[int], agent_config=None, resume: bool = False,
                command: Optional[str] = None, seed_layout: str = "unroll") -> list[dict]:
    """Train one agent per seed in one compiled program (``seed_layout``: see ``loop.SeedGroup``).

    Every seed gets its own run directory, in the same format as a single-seed run; each can also
    be resumed alone with ``qdot train --resume DIR``."""
    # Everything is checked before a run directory is created: a refused run leaves nothing behind.
    validate.validate_run(run, list(seeds))
    if agent_config is not None:
        validate.validate_agent(agent_config)
    dataset = open_dataset(run)
    runs = [r.resolved(dataset.domain) for r in seed_runs(run, list(seeds))]
    run = runs[0]
    validate.validate_resolved(run)
    if dataset.env_id is None:
        raise DataError(f"{dataset.path}: no evaluation environment is known for this file; pass --env-id")
    agent_config = resolve_agent_config(run.algo, agent_config or preset_config(run.algo, dataset.domain),
                                        run.steps)
    validate.validate_agent(agent_config)
    for r in runs:
        _check_workdir(r, resume)

    algo = agents.get(run.algo)
    transitions = training_transitions(algo, agent_config, dataset)
    fresh = [_make_run_state(r, agent_config, dataset, transitions) for r in runs]
    workdirs = [_prepare_workdir(r, agent_config, dataset, resume, command) for r in runs]
    states = [checkpoint.load(w, state) if resume and checkpoint.exists(w) else state
              for w, state in zip(workdirs, fresh)]
    steps_at = sorted({int(st["step"]) for st in states})
    if len(steps_at) > 1:
        raise DataError(f"{', '.join(map(str, workdirs))}: the seeds' checkpoints are at different steps "
                        f"{steps_at}; resume each alone with `qdot train --resume DIR`")
    step = steps_at[0]
    last_checkpoint = [step if resume and checkpoint.exists(w) else None for w in workdirs]
    for w in workdirs:
        for name in ("metrics.jsonl", "evaluations.jsonl"):
            _truncate_jsonl(w / name, step)

    logs = [loggers.open_loggers(r.log, w, step, json.loads((w / "config.json").read_text()))
            for r, w in zip(runs, workdirs)]
    group = loop.SeedGroup(algo, seed_layout, len(runs))
    data = loop.to_device(transitions)
    agents_, keys = group.pack([st["agent"] for st in states], [st["key"] for st in states])
    label = f"{run.algo} {run.dataset} s{','.join(str(r.seed) for r in runs)}"
    progress = _Progress(run.progress, run.steps, step, label)
    last_score, train_time, trained, eval_time = None, 0.0, 0, 0.0
    try:
        while step < run.steps:
            n = min(run.steps_per_call, run.steps - step)
            t0 = time.perf_counter()
            agents_, keys, metrics = group.chunk(n, run.batch_size)(agents_, data, keys)
            per_seed = group.metrics(metrics)
            dt = time.perf_counter() - t0
            step += n
            train_time, trained = train_time + dt, trained + n
            finite.check_chunk(group.unpack(agents_, keys)[0], per_seed, workdirs, step, n, last_checkpoint)
            for lg, m in zip(logs, per_seed):
                lg.log_metrics({"step": step, **m, "updates_per_s": n / dt})
            if step % run.eval_interval == 0 or step == run.steps:
                t0 = time.perf_counter()
                last_score = _evaluate_and_checkpoint(group, agents_, keys, runs, workdirs, dataset, step, logs)
                eval_time += time.perf_counter() - t0
                last_checkpoint = [step] * len(workdirs)
            progress.update(step, n / dt, last_score)
    finally:
        progress.close()
        for lg in logs:
            lg.close()

    finals = []
    data_score = dataset_normalized_return(dataset)
    for r, w in zip(runs, workdirs):
        last_eval = read_jsonl(w / "evaluations.jsonl")[-1]
        final = {
            "algo": r.algo, "dataset": r.dataset, "env_id": dataset.env_id, "seed": r.seed,
            "steps": step, "normalized_score": last_eval["normalized_score"], "return": last_eval["return"],
            "eval_episodes": r.eval_episodes, "seeds_in_program": len(runs), "seed_layout": seed_layout,
            "data_normalized_return": data_score,
            "updates_per_s_this_session": (trained / train_time) if train_time else None,
            # wall time of this session's training calls (compilation included) and of its
            # evaluations + checkpoints, for the share of time evaluation costs (issue 5)
            "train_s_this_session": train_time, "eval_s_this_session": eval_time,
            **provenance(command),
        }
        (w / "final.json").write_text(json.dumps(final, indent=2))
        finals.append(final)
    return finals


def _evaluate_and_checkpoint(group, agents_, keys, runs, workdirs, dataset: Dataset, step: int, logs):
    """All seeds' evaluation episodes in lockstep (one batched policy call per time step), then
    one atomic checkpoint per seed. Returns the mean normalised score (for the progress bar)."""
    episodes = runs[0].eval_episodes
    seeds = [s for r in runs for s in evaluation.episode_seeds(r.seed, episodes)]
    k = len(runs)

    def policy(obs):
        return group.act(agents_, obs.reshape(k, episodes, -1)).reshape(k * episodes, -1)

    returns = evaluation.run_episodes(policy, dataset.env_id, seeds, dataset.max_episode_steps).reshape(k, episodes)
    scores = []
    for i, (agent, key) in enumerate(zip(*group.unpack(agents_, keys))):
        norm = dataset.normalize(returns[i])
        record = {"step": step, "return": float(returns[i].mean()), "returns": returns[i].tolist(),
                  "normalized_score": None if norm is None else float(norm.mean()),
                  "normalized_scores": None if norm is None else norm.tolist()}
        logs[i].log_evaluation(record)
        checkpoint.save(workdirs[i], {"agent": agent, "key": key, "step": np.int64(step)})
        scores.append(record["normalized_score"])
    return None if None in scores else float(np.mean(scores))


def read_jsonl(path: Path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]


def resume_run(workdir, command: Optional[str] = None) -> list[dict]:
    """Continue a killed run; a folder of seed runs (``--seeds`` with ``--workdir``) resumes together."""
    workdir = Path(workdir)
    cfg_path = workdir / "config.json"
    seed_dirs = sorted(workdir.glob("s*/config.json"))
    if not cfg_path.exists() and seed_dirs:
        read = [read_run_config(p) for p in seed_dirs]
        _, run, agent_config = read[0]
        run.workdir = str(workdir)
        return train_seeds(run, [r.seed for _, r, _ in read], agent_config,
                           resume=True, command=command, seed_layout=run.seed_layout)
    if not cfg_path.exists():
        raise DataError(f"{cfg_path}: file not found (expected a run directory made by `qdot train`)")
    _, run, agent_config = read_run_config(cfg_path)
    run.workdir = str(workdir)
    return [train_and_evaluate(run, agent_config, resume=True, command=command)]


def read_run_config(cfg_path: Path):
    """(config.json's content, its RunConfig, its algorithm config); a DataError names what is wrong."""
    cfg_path = Path(cfg_path)
    try:
        cfg = json.loads(cfg_path.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{cfg_path}: cannot be read (expected a run's config.json): {err}") from None
    except ValueError as err:
        raise DataError(f"{cfg_path}: not valid JSON (expected a run's config.json written by `qdot train`): "
                        f"{err}") from None
    try:
        run = run_config_from_dict(cfg["run"])
        agent_config = config_from_dict(cfg["algo"], cfg["agent"])
        data = cfg["data"]
        for key in ("obs_dim", "act_dim"):
            if not isinstance(data[key], int) or data[key] < 1:
                raise ValueError(f"data.{key} is {data[key]!r}, expected a positive integer")
    except KeyError as err:
        raise DataError(f"{cfg_path}: key {err} is missing (expected a run's config.json written by "
                        f"`qdot train`)") from None
    except (TypeError, ValueError, AttributeError) as err:
        raise DataError(f"{cfg_path}: not a qdot run config ({' '.join(str(err).split())})") from None
    return cfg, run, agent_config


@dataclasses.dataclass
class Run:
    """A loaded run: its configs, evaluations and trained agent."""

    workdir: Path
    config: dict
    agent: object
    step: int

    @property
    def algo(self):
        return agents.get(self.config["algo"])

    @functools.cached_property
    def _act(self):
        return jax.jit(self.algo.act)

    @functools.cached_property
    def _transport(self):
        return jax.jit(self.algo.transport_actions)

    @property
    def evaluations(self) -> list[dict]:
        return read_jsonl(self.workdir / "evaluations.jsonl")

    @property
    def final(self) -> Optional[dict]:
        p = self.workdir / "final.json"
        return json.loads(p.read_text()) if p.exists() else None

    def act(self, observations) -> np.ndarray:
        """Deterministic actions for a batch (or one) of observations."""
        obs = np.asarray(observations, dtype=np.float32)
        out = np.asarray(self._act(self.agent, np.atleast_2d(obs)))
        return out[0] if obs.ndim == 1 else out

    def transport(self, observations, actions) -> np.ndarray:
        """T(s, a) = grad_a psi(s, a) of a Q-DOT run."""
        if not hasattr(self.algo, "transport_actions"):
            raise ValueError(f"{self.workdir}: a {self.config['algo']} run has no transport map")
        obs = np.atleast_2d(np.asarray(observations, dtype=np.float32))
        act = np.atleast_2d(np.asarray(actions, dtype=np.float32))
        out = np.asarray(self._transport(self.agent, obs, act))
        return out[0] if np.ndim(actions) == 1 else out


def load_run(workdir) -> Run:
    workdir = Path(workdir)
    cfg_path = workdir / "config.json"
    if not cfg_path.exists():
        raise DataError(f"{cfg_path}: file not found (expected a run directory made by `qdot train`)")
    if not checkpoint.exists(workdir):
        raise DataError(f"{workdir / checkpoint.CHECKPOINT_NAME}: file not found (the run has no checkpoint yet)")
    cfg, run, agent_config = read_run_config(cfg_path)
    validate.validate_agent(agent_config)
    algo = agents.get(cfg["algo"])
    template = {"agent": algo.create(agent_config, cfg["data"]["obs_dim"], cfg["data"]["act_dim"],
                                     run.seed, run.steps),
                "key": jax.random.PRNGKey(0), "step": np.int64(0)}
    state = checkpoint.load(workdir, template)
    return Run(workdir, cfg, state["agent"], int(state["step"]))


def evaluate_run(workdir, episodes: Optional[int] = None) -> dict:
    """Re-evaluate a run's checkpoint (``qdot eval``); returns returns and normalised scores."""
    if episodes is not None:
        validate.check_int("episodes", episodes, 1, validate.MAX_EVAL_EPISODES)
    r = load_run(workdir)
    data = r.config["data"]
    episodes = r.config["run"]["eval_episodes"] if episodes is None else episodes
    validate.check_int("eval_episodes", episodes, 1, validate.MAX_EVAL_EPISODES)
    if not isinstance(data.get("env_id"), str):
        raise DataError(f"{r.workdir / 'config.json'}: key 'data.env_id' is {data.get('env_id')!r} "
                        f"(expected the Gymnasium environment the run is evaluated on)")
    action_bounds(data["env_id"])  # a clear error if the environment cannot be created
    spec_steps = registry.resolve(r.config["dataset"], r.config["run"].get("data_dir")).max_episode_steps \
        if r.config["dataset"] in registry.known_ids() else None
    returns = evaluation.evaluate(r.act, data["env_id"], episodes, r.config["run"]["seed"], spec_steps)
    out = {"step": r.step, "episodes": episodes, "return": float(returns.mean()), "returns": returns.tolist()}
    if data["ref_min"] is not None and data["ref_max"] is not None:
        norm = 100.0 * (returns - data["ref_min"]) / (data["ref_max"] - data["ref_min"])
        out["normalized_score"] = float(norm.mean())
        out["normalized_score_stderr"] = float(norm.std(ddof=1) / np.sqrt(len(norm))) if len(norm) > 1 else 0.0
    return out
