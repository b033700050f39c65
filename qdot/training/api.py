"""The importable API of a run directory: :func:`load_run` (``qdot.load_run``) gives a :class:`Run`
with its configs, evaluations and trained agent; :func:`evaluate_run` re-evaluates its checkpoint
(``qdot eval``)."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from qdot import agents
from qdot.data import registry
from qdot.data.loader import action_bounds
from qdot.errors import DataError, EnvCreationError
from qdot.training import checkpoint, evaluation, loop, validate
from qdot.training.rundir import RunDir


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
        return jax.jit(self.algo.transport)

    @property
    def evaluations(self) -> list[dict]:
        return RunDir(self.workdir).evaluations()

    @property
    def final(self) -> Optional[dict]:
        return RunDir(self.workdir).final()

    def act(self, observations) -> np.ndarray:
        """Deterministic actions for a batch (or one) of observations."""
        obs = np.asarray(observations, dtype=np.float32)
        out = np.asarray(self._act(self.agent, np.atleast_2d(obs)))
        return out[0] if obs.ndim == 1 else out

    def policy(self, episodes: int):
        """What evaluates ``episodes`` episodes in lockstep: :meth:`act`, or for a policy with a context
        of its episode (DT) a :class:`~qdot.envs.rollout.StatefulPolicy` keeping one per episode."""
        if self.algo.step_context is None:
            return self.act
        return loop.SeedGroup(self.algo, "unroll", 1).context_policy([self.agent], episodes)

    def transport(self, observations, actions) -> np.ndarray:
        """T(s, a) = grad_a psi(s, a) of a Q-DOT run."""
        if self.algo.transport is None:
            raise DataError(f"{self.workdir}: {self.config['algo']} runs have no transport map T(s, a) "
                            f"(expected a Q-DOT run)")
        obs = np.atleast_2d(np.asarray(observations, dtype=np.float32))
        act = np.atleast_2d(np.asarray(actions, dtype=np.float32))
        out = np.asarray(self._transport(self.agent, obs, act))
        return out[0] if np.ndim(actions) == 1 else out


def load_run(workdir) -> Run:
    workdir = Path(workdir)
    rundir = RunDir(workdir)
    if not rundir.has_config():
        raise DataError(f"{rundir.config_path}: file not found (expected a run directory made by `qdot train`)")
    if not checkpoint.exists(workdir):
        raise DataError(f"{workdir / checkpoint.CHECKPOINT_NAME}: file not found (the run has no checkpoint yet)")
    cfg, run, agent_config = rundir.configs()
    validate.validate_agent(agent_config)
    algo = agents.get(cfg["algo"])
    template = {"agent": algo.create(agent_config, cfg["data"]["obs_dim"], cfg["data"]["act_dim"],
                                     run.seed, run.steps),
                "key": jax.random.PRNGKey(0), "step": np.int64(0)}
    state = checkpoint.load(workdir, template)
    return Run(workdir, cfg, state["agent"], int(state["step"]))


def recorded_episode_limit(config: dict, source: str = "config.json") -> Optional[int]:
    """The episode limit a run's evaluations use: config.json's ``data.max_episode_steps``. A run
    directory from before it was recorded gets what its training used then: a dataset id's limit,
    1000 for a D4RL-layout file by path, the environment's own (None) for a Minari dataset."""
    data = config.get("data") or {}
    if "max_episode_steps" in data:
        steps = data["max_episode_steps"]
        if steps is not None and (not isinstance(steps, int) or isinstance(steps, bool) or steps < 1):
            raise DataError(f"{source}: key 'data.max_episode_steps' is {steps!r} (expected a positive integer "
                            f"or null)")
        return steps
    dataset = config.get("dataset")
    if dataset in registry.known_ids():
        return registry.resolve(dataset, (config.get("run") or {}).get("data_dir")).max_episode_steps
    path = str(data.get("path") or dataset or "")
    return registry.LOCOMOTION_EPISODE_STEPS if Path(path).suffix in (".hdf5", ".h5") else None


def recorded_scoring(config: dict) -> dict:
    """How a run is scored: config.json's ``data.score`` (protocol, scale, ref_min, ref_max, source),
    else, for a run directory from before it was recorded, :func:`registry.legacy_scoring`."""
    return registry.run_scoring(config)


def evaluate_run(workdir, episodes: Optional[int] = None) -> dict:
    """Re-evaluate a run's checkpoint (``qdot eval``) with the episode limit and scoring its training
    used (config.json); returns returns, normalised scores, the limit and the scoring."""
    if episodes is not None:
        validate.check_eval_episodes("episodes", episodes)
    r = load_run(workdir)
    data = r.config["data"]
    episodes = r.config["run"]["eval_episodes"] if episodes is None else episodes
    validate.check_eval_episodes("eval_episodes", episodes)
    if not isinstance(data.get("env_id"), str):
        raise DataError(f"{RunDir(r.workdir).config_path}: key 'data.env_id' is {data.get('env_id')!r} "
                        f"(expected the Gymnasium environment the run is evaluated on)")
    try:
        action_bounds(data["env_id"])  # a clear error if the environment cannot be created
    except EnvCreationError as err:
        raise EnvCreationError(f"{RunDir(r.workdir).config_path}: key 'data.env_id': {err}") from None
    steps = recorded_episode_limit(r.config, str(RunDir(r.workdir).config_path))
    score = recorded_scoring(r.config)
    returns = evaluation.evaluate(r.policy(episodes), data["env_id"], episodes, r.config["run"]["seed"], steps)
    out = {"step": r.step, "episodes": episodes, "return": float(returns.mean()), "returns": returns.tolist(),
           "max_episode_steps": steps, "score": score}
    lo, hi = score.get("ref_min"), score.get("ref_max")
    if lo is not None and hi is not None:
        norm = 100.0 * (returns - lo) / (hi - lo)
        out["normalized_score"] = float(norm.mean())
        out["normalized_score_stderr"] = float(norm.std(ddof=1) / np.sqrt(len(norm))) if len(norm) > 1 else 0.0
    return out
