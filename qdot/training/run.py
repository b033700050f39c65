"""Training runs: ``train_and_evaluate(run_config, agent_config)``, ``train_seeds`` (several seeds in
one compiled program) and ``resume_run``. The run directory's files are described in
:mod:`qdot.training.rundir`; loading a finished run is :mod:`qdot.training.api`.

``train_and_evaluate(..., resume=True)`` continues from the checkpoint. Chunk boundaries depend only
on the step, every random draw comes from keys stored in the checkpoint and evaluation seeds are
fixed, so a resumed run ends with exactly the parameters and scores of an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
import time
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from qdot import agents
from qdot.data.digest import content_sha256
from qdot.data.loader import Dataset, load_dataset
from qdot.errors import (ConfigError, DataError, DivergenceError, is_out_of_memory, out_of_memory_error,
                         refuse_file_in_the_way)
from qdot.training import checkpoint, evaluation, finite, loggers, loop, validate
from qdot.training.config import RunConfig
from qdot.training.progress import TrainingProgress
from qdot.training.provenance import provenance
from qdot.training.rundir import RunDir, RunLock

#: Offset folded into the seed for the minibatch-sampling key (separate from init keys).
SAMPLING_KEY_SALT = 1


def preset_config(algo_name: str, domain: str, **overrides):
    return agents.get(algo_name).preset(domain, **overrides)


def resolve_agent_config(algo_name: str, config, total_steps: int, dataset: Optional[Dataset] = None):
    """Settings that depend on the run's length (AdvW's warm-up) or on the dataset (DT's target
    return), fixed before config.json is written."""
    algo = agents.get(algo_name)
    if algo.resolve_config is not None:
        config = algo.resolve_config(config, total_steps)
    if algo.resolve_data is not None and dataset is not None:
        config = algo.resolve_data(config, dataset)
    return config


def dataset_normalized_return(dataset: Dataset) -> Optional[float]:
    """The mean normalised return of the dataset's own trajectories (what its behaviour policy scored)."""
    t = dataset.transitions
    returns = [float(np.sum(dataset.raw_rewards[s:e])) for s, e in t.trajectory_bounds()]
    norm = dataset.normalize(returns) if returns else None
    return None if norm is None else float(np.mean(norm))


def open_dataset(run: RunConfig) -> Dataset:
    """Load the run's dataset. A generated dataset must exist already: ``qdot train`` makes a missing
    one first (:func:`qdot.behaviour.make.ensure_dataset`)."""
    return load_dataset(run.dataset, run.preprocessing, run.data_dir, run.env_id, ref_scale=run.ref_scale)


def training_transitions(algo, agent_config, dataset: Dataset):
    """The transitions an algorithm trains on (10%BC keeps its best trajectories only)."""
    if algo.select_transitions is not None:
        return algo.select_transitions(dataset.transitions, dataset.raw_rewards, agent_config)
    return dataset.transitions


def _make_run_state(run: RunConfig, agent_config, dataset: Dataset, transitions):
    algo = agents.get(run.algo)
    agent = algo.create(agent_config, transitions.obs_dim, transitions.act_dim, run.seed, run.steps)
    if algo.fit_data is not None:
        agent = algo.fit_data(agent, transitions)
    key = jax.random.fold_in(jax.random.PRNGKey(run.seed), SAMPLING_KEY_SALT)
    return {"agent": agent, "key": key, "step": np.int64(0)}


def _check_workdir(run: RunConfig, resume: bool) -> None:
    """Refuse a workdir that is (or lies under) a file, or that already holds a run, creating nothing."""
    workdir = Path(run.workdir)
    refuse_file_in_the_way(workdir, f"--workdir {workdir}", "a directory, or a path that does not exist yet")
    if not resume and checkpoint.exists(workdir):
        raise DataError(f"{workdir}: already holds a run; continue it with `qdot train --resume {workdir}` "
                        f"or choose another --workdir")


def _data_sha256(dataset: Dataset) -> Optional[str]:
    """The dataset's content hash (:mod:`qdot.data.digest`); None for data not read from a path."""
    path = Path(dataset.path)
    return content_sha256(path) if path.exists() else None


def _check_same_data(runs: list[RunConfig], dataset: Dataset, current: Optional[str]) -> None:
    """``--resume``: refuse a dataset whose bytes differ from those the run started on (config.json's
    ``data.sha256``; a run directory from before it was recorded is not checked)."""
    for r in runs:
        rundir = RunDir(Path(r.workdir))
        if not rundir.has_config():
            continue
        recorded = (rundir.config().get("data") or {}).get("sha256")
        if recorded and current != recorded:
            raise DataError(f"{rundir.config_path}: key 'data.sha256': the run started on {dataset.path} with "
                            f"sha256 {recorded[:16]}..., the file now has {str(current)[:16]}...; expected the same "
                            f"data to resume bit for bit (start a new run to train on the new data)")


def _prepare_workdir(run: RunConfig, agent_config, dataset: Dataset, resume: bool, command,
                     sha256: Optional[str] = None) -> Path:
    workdir = Path(run.workdir)
    _check_workdir(run, resume)
    try:
        workdir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--workdir {workdir}: cannot be created: {err}") from None
    rundir = RunDir(workdir)
    if not rundir.has_config():
        record = {
            "algo": run.algo, "dataset": run.dataset, "run": dataclasses.asdict(run),
            "agent": dataclasses.asdict(agent_config),
            "data": {"id": dataset.id, "path": str(dataset.path), "sha256": sha256,
                     "env_id": dataset.env_id,
                     "domain": dataset.domain, "ref_min": dataset.ref_min, "ref_max": dataset.ref_max,
                     "transitions": len(dataset.transitions), "obs_dim": dataset.transitions.obs_dim,
                     "act_dim": dataset.transitions.act_dim,
                     # the evaluation episode limit and the scoring (training's evaluations and `qdot eval`)
                     "max_episode_steps": dataset.episode_limit(), "score": dataset.score.as_dict()},
            **provenance(command),
        }
        rundir.write_config(record)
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
                command: Optional[str] = None, seed_layout: Optional[str] = None) -> list[dict]:
    """Train one agent per seed in one compiled program (``seed_layout``, default ``run.seed_layout``:
    see ``loop.SeedGroup``; the layout used is the one config.json records, which ``--resume`` reuses).

    Every seed gets its own run directory, in the same format as a single-seed run; each can also
    be resumed alone with ``qdot train --resume DIR``."""
    if seed_layout is not None:
        run = dataclasses.replace(run, seed_layout=seed_layout)
    seed_layout = run.seed_layout
    # Everything is checked before a run directory is created: a refused run leaves nothing behind.
    validate.validate_run(run, list(seeds))
    loggers.check_backends(run.log)
    if agent_config is not None:
        validate.validate_agent(agent_config)
    dataset = open_dataset(run)
    runs = [r.resolved(dataset.domain) for r in seed_runs(run, list(seeds))]
    run = runs[0]
    validate.validate_resolved(run)
    if dataset.env_id is None:
        raise DataError(f"{dataset.path}: no evaluation environment is known for this file; pass --env-id")
    agent_config = resolve_agent_config(run.algo, agent_config or preset_config(run.algo, dataset.domain),
                                        run.steps, dataset)
    validate.validate_agent(agent_config)
    for r in runs:
        _check_workdir(r, resume)
    sha256 = _data_sha256(dataset)
    if resume:
        _check_same_data(runs, dataset, sha256)

    algo = agents.get(run.algo)
    transitions = training_transitions(algo, agent_config, dataset)
    try:
        fresh = [_make_run_state(r, agent_config, dataset, transitions) for r in runs]
    except Exception as err:
        if is_out_of_memory(err):
            raise out_of_memory_error(err, f"--algo {run.algo}: the initial parameters", _memory_sizes(run, runs)) \
                from None
        raise
    made = _folders_to_make([Path(r.workdir) for r in runs])
    workdirs = [_prepare_workdir(r, agent_config, dataset, resume, command, sha256) for r in runs]
    try:
        with contextlib.ExitStack() as held:
            for w in workdirs:  # refuse a run directory another process is training, before touching its files
                held.enter_context(RunLock(w))
            return _train_locked(run, runs, workdirs, algo, dataset, transitions, fresh, resume, command,
                                 seed_layout, agent_config)
    except Exception as err:
        if not is_out_of_memory(err):
            raise
        if any(checkpoint.exists(w) for w in workdirs):  # trained before it ran out: keep, resumable
            kept = f"; the last checkpoint is kept (qdot train --resume {workdirs[0]})"
        else:  # nothing trained: like a refused run, leave nothing behind
            for folder in made:
                shutil.rmtree(folder, ignore_errors=True)
            kept = ""
        raise out_of_memory_error(err, f"--algo {run.algo}: the training program", _memory_sizes(run, runs) + kept) \
            from None


def _memory_sizes(run: RunConfig, runs: list) -> str:
    """The options that size a training program's memory, for an out-of-memory line."""
    widths = {"dt": ["--context-len", "--embed-dim", "--n-layers"], "cql": ["--hidden-dims", "--n-actions"]}
    sizes = ["--batch-size", *widths.get(run.algo, ["--hidden-dims"])]
    if len(runs) > 1:
        sizes.append(f"the number of --seeds ({len(runs)})")
    return ", ".join(sizes[:-1]) + " or " + sizes[-1]


def _folders_to_make(workdirs: list[Path]) -> list[Path]:
    """The outermost folders that making ``workdirs`` creates (what a run that trained nothing removes)."""
    made = []
    for w in workdirs:
        top = None
        for p in (w, *w.parents):
            if p.exists():
                break
            top = p
        if top is not None and top not in made:
            made.append(top)
    return made


def _train_locked(run, runs, workdirs, algo, dataset, transitions, fresh, resume, command, seed_layout,
                  agent_config) -> list[dict]:
    """The training loop of :func:`train_seeds`, while this process holds every run directory's lock."""
    states = [checkpoint.load(w, state) if resume and checkpoint.exists(w) else state
              for w, state in zip(workdirs, fresh)]
    steps_at = sorted({int(st["step"]) for st in states})
    if len(steps_at) > 1:
        raise DataError(f"{', '.join(map(str, workdirs))}: the seeds' checkpoints are at different steps "
                        f"{steps_at}; resume each alone with `qdot train --resume DIR`")
    step = steps_at[0]
    last_checkpoint = [step if resume and checkpoint.exists(w) else None for w in workdirs]
    for w in workdirs:
        RunDir(w).truncate(step)

    logs = [loggers.open_loggers(r.log, w, step, RunDir(w).config())
            for r, w in zip(runs, workdirs)]
    # transitions, or (DT) trajectory windows with returns-to-go over the raw rewards
    group = loop.SeedGroup(algo, seed_layout, len(runs), loop.batch_sampler(algo, agent_config))
    data = loop.device_data(algo, transitions, dataset.raw_rewards)
    agents_, keys = group.pack([st["agent"] for st in states], [st["key"] for st in states])
    label = f"{run.algo} {run.dataset} s{','.join(str(r.seed) for r in runs)}"
    progress = TrainingProgress(run.progress, run.steps, step, label)
    last_score, train_time, trained, eval_time = None, 0.0, 0, 0.0

    def write(at: int, returns, states) -> Optional[float]:  # an evaluated step: its records, then checkpoints
        score = _record_and_checkpoint(runs, workdirs, dataset, at, returns, states, logs)
        last_checkpoint[:] = [at] * len(workdirs)
        return score

    evaluator = None
    try:
        if run.eval_workers:  # evaluations on CPU worker processes (qdot.training.async_eval)
            from qdot.training.async_eval import AsyncEvaluator

            evaluator = AsyncEvaluator(run.eval_workers, run.algo, agent_config, transitions.obs_dim,
                                       transitions.act_dim, dataset.env_id, dataset.max_episode_steps, write)
        while step < run.steps:
            n = min(run.steps_per_call, run.steps - step)
            t0 = time.perf_counter()
            agents_, keys, metrics = group.chunk(n, run.batch_size)(agents_, data, keys)
            per_seed = group.metrics(metrics)
            dt = time.perf_counter() - t0
            step += n
            train_time, trained = train_time + dt, trained + n
            try:
                finite.check_chunk(group.unpack(agents_, keys)[0], per_seed, workdirs, step, n, last_checkpoint)
            except DivergenceError:
                if evaluator is None or not evaluator.pending:
                    raise
                evaluator.drain(block=True)  # the pending steps were finite: write them, then refuse
                finite.check_chunk(group.unpack(agents_, keys)[0], per_seed, workdirs, step, n, last_checkpoint)
            for lg, m in zip(logs, per_seed):
                lg.log_metrics({"step": step, **m, "updates_per_s": n / dt})
            if step % run.eval_interval == 0 or step == run.steps:
                t0 = time.perf_counter()
                if evaluator is None:
                    last_score = _evaluate_and_checkpoint(group, agents_, keys, runs, dataset, step, write)
                else:
                    agents_list, keys_list = group.unpack(agents_, keys)
                    evaluator.submit(step, agents_list, keys_list, runs)
                    last_score = _latest(evaluator.drain(block=step == run.steps), last_score)
                eval_time += time.perf_counter() - t0
            elif evaluator is not None:
                last_score = _latest(evaluator.drain(), last_score)
            progress.update(step, n / dt, last_score)
    finally:
        if evaluator is not None:
            evaluator.close()
        progress.close()
        for lg in logs:
            lg.close()

    finals = []
    data_score = dataset_normalized_return(dataset)
    for r, w in zip(runs, workdirs):
        last_eval = RunDir(w).evaluations()[-1]
        final = {
            "algo": r.algo, "dataset": r.dataset, "env_id": dataset.env_id, "seed": r.seed,
            "steps": step, "normalized_score": last_eval["normalized_score"], "return": last_eval["return"],
            "eval_episodes": r.eval_episodes, "seeds_in_program": len(runs), "seed_layout": seed_layout,
            "data_normalized_return": data_score, "score": dataset.score.as_dict(),
            "updates_per_s_this_session": (trained / train_time) if train_time else None,
            # wall time of this session's training calls (compilation included) and of its
            # evaluations + checkpoints: the share of its time a run spends evaluating
            "train_s_this_session": train_time, "eval_s_this_session": eval_time,
            **provenance(command),
        }
        RunDir(w).write_final(final)
        finals.append(final)
    return finals


def _evaluate_and_checkpoint(group, agents_, keys, runs, dataset: Dataset, step: int, write):
    """All seeds' evaluation episodes in lockstep (one batched policy call per time step), then
    ``write`` (:func:`_record_and_checkpoint`). Returns the mean normalised score (for the progress bar)."""
    episodes = runs[0].eval_episodes
    seeds = [s for r in runs for s in evaluation.episode_seeds(r.seed, episodes)]
    returns = evaluation.run_episodes(group.policy(agents_, episodes), dataset.env_id, seeds,
                                      dataset.max_episode_steps).reshape(len(runs), episodes)
    states = [{"agent": agent, "key": key, "step": np.int64(step)} for agent, key in zip(*group.unpack(agents_, keys))]
    return write(step, list(returns), states)


def _latest(score, before):
    return before if score is None else score


def _record_and_checkpoint(runs, workdirs, dataset: Dataset, step: int, returns, states, logs) -> Optional[float]:
    """One evaluated step: each seed's record in evaluations.jsonl, then its atomic checkpoint.
    Returns the mean normalised score (None where the dataset has no reference returns)."""
    scores = []
    for i, state in enumerate(states):
        norm = dataset.normalize(returns[i])
        record = {"step": step, "return": float(returns[i].mean()), "returns": returns[i].tolist(),
                  "normalized_score": None if norm is None else float(norm.mean()),
                  "normalized_scores": None if norm is None else norm.tolist(),
                  "protocol": dataset.score.protocol, "scale": dataset.score.scale}
        logs[i].log_evaluation(record)
        checkpoint.save(workdirs[i], state)
        scores.append(record["normalized_score"])
    return None if None in scores else float(np.mean(scores))


def _recorded_scale(cfg: dict, run: RunConfig) -> RunConfig:
    """A run directory from before config.json recorded its scoring resumes on the scale it was
    scored on (:func:`qdot.data.registry.legacy_scoring`), not on today's default."""
    from qdot.data import registry

    if run.ref_scale is not None or "score" in (cfg.get("data") or {}):
        return run
    scale = registry.legacy_scoring(cfg)["scale"]
    return dataclasses.replace(run, ref_scale=scale) if scale in registry.REF_SCALES else run


def resume_run(workdir, command: Optional[str] = None) -> list[dict]:
    """Continue a killed run; a folder of seed runs (``--seeds`` with ``--workdir``) resumes together."""
    rundir = RunDir(workdir)
    seed_dirs = rundir.seed_dirs()
    if not rundir.has_config() and seed_dirs:
        read = [d.configs() for d in seed_dirs]
        cfg, run, agent_config = read[0]
        run.workdir = str(workdir)
        run = _recorded_scale(cfg, run)
        return train_seeds(run, [r.seed for _, r, _ in read], agent_config,
                           resume=True, command=command, seed_layout=run.seed_layout)
    if not rundir.has_config():
        raise DataError(f"{rundir.config_path}: file not found (expected a run directory made by `qdot train`)")
    cfg, run, agent_config = rundir.configs()
    run.workdir = str(workdir)
    run = _recorded_scale(cfg, run)
    return [train_and_evaluate(run, agent_config, resume=True, command=command)]
