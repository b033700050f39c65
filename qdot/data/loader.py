"""One entry point from a dataset id or path to preprocessed training transitions."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import numpy as np

from qdot.data import d4rl, minari, registry
from qdot.errors import DataError, EnvCreationError
from qdot.data.transitions import (
    ACTION_CLIP_EPS,
    Preprocessing,
    Transitions,
    clip_actions,
    resolve_reward_transform,
    transform_rewards,
)


@dataclasses.dataclass
class Dataset:
    """Preprocessed transitions plus what evaluation needs (environment, episode limit, scoring)."""

    id: str
    path: Path
    env_id: Optional[str]
    domain: str
    ref_min: Optional[float]
    ref_max: Optional[float]
    """The dataset's own reference returns (random, expert): a D4RL id's, a file's
    ``ref_min_score`` / ``ref_max_score`` attributes, a Minari dataset's metadata; None when absent.
    The score uses :attr:`score`'s references, which ``--ref-scale`` chooses."""
    max_episode_steps: Optional[int]
    """Evaluation episode limit: D4RL's per domain and maze for D4RL-layout data
    (:func:`registry.d4rl_episode_limit`), else the environment's own (None: left to the
    environment, as for a Minari dataset recorded with its limit; :meth:`episode_limit` says it)."""
    transitions: Transitions
    raw_rewards: np.ndarray
    """Rewards before the reward transform (for return statistics)."""
    attrs: dict
    score: Optional[registry.Scoring] = None
    """How evaluation episodes are scored (protocol, reference scale and returns)."""

    def normalize(self, returns):
        """The score of returns: 100 (R − ref_min) / (ref_max − ref_min) with :attr:`score`'s
        references (success rate × 100 for AntMaze, tasks × 25 for Kitchen); None without them."""
        if self.score is not None:
            return self.score.normalize(returns)
        if self.ref_min is None or self.ref_max is None:
            return None
        return 100.0 * (np.asarray(returns, dtype=np.float64) - self.ref_min) / (self.ref_max - self.ref_min)

    def episode_limit(self) -> Optional[int]:
        """The episode limit evaluation uses (this one, else the environment's own)."""
        if self.max_episode_steps is not None or self.env_id is None:
            return self.max_episode_steps
        return env_episode_limit(self.env_id)


def env_episode_limit(env_id: str) -> Optional[int]:
    """The episode limit of ``make_env(env_id)``: a ``max_episode_steps`` among the id's JSON
    arguments, else the registered one (None where there is none, or the id is unknown)."""
    import gymnasium as gym

    from qdot import envs

    name, kwargs = envs.split_env_id(env_id)
    if kwargs.get("max_episode_steps") is not None:
        return int(kwargs["max_episode_steps"])
    if name not in gym.registry and (name.startswith("qdot/") or envs._needs_robotics(name)):
        try:  # as make_env does: Gymnasium-Robotics only for the ids that need it (it prints on import)
            envs.ensure_robotics()
        except DataError:
            return None
    spec = gym.registry.get(name)
    return None if spec is None else spec.max_episode_steps


def env_spaces(env_id: str) -> tuple[int, int]:
    """(flat observation size, action size) of the evaluation environment, as qdot builds it
    (:func:`qdot.envs.make_env`: Gymnasium-Robotics on demand, Dict observations flattened, qdot's
    D4RL AntMaze / Kitchen layouts)."""
    from qdot import envs

    return envs.space_sizes(env_id)


def check_env_match(t: Transitions, env_id: str, source: str) -> None:
    obs_dim, act_dim = env_spaces(env_id)
    if t.obs_dim != obs_dim:
        raise DataError(f"{source}: key 'observations': width {t.obs_dim} does not match the evaluation "
                        f"environment {env_id}, which expects {obs_dim}")
    if t.act_dim != act_dim:
        raise DataError(f"{source}: key 'actions': width {t.act_dim} does not match the evaluation "
                        f"environment {env_id}, which expects {act_dim}")


def _env_attr(value, source: str, where: str) -> Optional[str]:
    if value is None or isinstance(value, str):
        return value or None
    raise DataError(f"{source}: {where}: expected a Gymnasium environment id (a string), found {value!r}")


def _ref_scores(lo, hi, source: str):
    """Reference returns (random, expert) as floats; both absent or both finite and different."""
    if lo is None or hi is None:
        return None, None
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise DataError(f"{source}: ref_min_score / ref_max_score: expected two numbers, found "
                        f"{lo!r} and {hi!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo == hi:
        raise DataError(f"{source}: ref_min_score / ref_max_score: expected two different finite numbers, "
                        f"found {lo} and {hi}")
    return lo, hi


def action_bounds(env_id: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of a Gymnasium task's action box."""
    from qdot import envs

    env = envs.make_env(env_id)  # Gymnasium-Robotics and qdot's D4RL ids too; DataError if it fails
    try:
        space = env.action_space
        return (np.asarray(getattr(space, "low", -np.inf), np.float64).reshape(-1),
                np.asarray(getattr(space, "high", np.inf), np.float64).reshape(-1))
    finally:
        env.close()


def check_action_box(t: Transitions, bounds, source: str, env_id: Optional[str] = None) -> None:
    """Dataset actions inside the action box, up to the clipping tolerance (IQL's 1e-5)."""
    low, high = (np.broadcast_to(np.asarray(b, np.float64), (t.act_dim,)) for b in bounds)
    tol_lo, tol_hi = (ACTION_CLIP_EPS * np.maximum(1.0, np.abs(b)) for b in (low, high))
    a = t.actions
    bad = (a < low - tol_lo) | (a > high + tol_hi)
    if bad.any():
        row, col = (int(x) for x in np.argwhere(bad)[0])
        box = (f"the action box of {env_id}" if env_id else "the action box") + \
              (f" [{low[col]:g}, {high[col]:g}]" if np.ptp(low) == 0 and np.ptp(high) == 0 else
               f" (column {col}: [{low[col]:g}, {high[col]:g}])")
        raise DataError(f"{source}: key 'actions': expected values within {box}, found {a[row, col]:g} "
                        f"at row {row}, column {col} ({int(bad.any(axis=1).sum())} rows outside)")


def check_transitions(t: Transitions, source: str) -> None:
    """What every agent relies on: non-empty, equal lengths, 2-d observations and actions, finite float32."""
    n = len(t)
    if n == 0:
        raise DataError(f"{source}: key 'observations': no transitions (expected at least one)")
    for f in dataclasses.fields(t):
        arr = getattr(t, f.name)
        ndim = 2 if f.name in ("observations", "actions", "next_observations") else 1
        if arr.ndim != ndim or arr.shape[0] != n or arr.dtype != np.float32:
            raise DataError(f"{source}: '{f.name}': expected a {ndim}-d float32 array of {n} rows, found "
                            f"shape {arr.shape} and dtype {arr.dtype}")
        if not np.isfinite(arr).all():
            raise DataError(f"{source}: '{f.name}': expected finite values after preprocessing, found NaN/inf")


def load_dataset(id_or_path: str, prep: Preprocessing = Preprocessing(), data_dir=None,
                 env_id: Optional[str] = None, check_env: bool = True,
                 ref_scale: Optional[str] = None) -> Dataset:
    """Read, validate and preprocess a dataset (D4RL file, generated file or Minari directory).

    The domain, the episode limit and the scoring follow the evaluation environment (``env_id``, else
    the id's, the file's ``env_id`` attribute or the Minari dataset's spec); ``ref_scale``
    (``--ref-scale``: d4rl or dataset; None: D4RL's where it has the task) chooses the locomotion
    reference returns (:func:`registry.scoring`)."""
    spec = registry.resolve(id_or_path, data_dir)
    ref_min, ref_max, env, domain, attrs = spec.ref_min, spec.ref_max, spec.env_id, spec.domain, {}
    steps = spec.max_episode_steps
    if spec.format == "d4rl":
        if spec.generated and not spec.path.exists():
            raise DataError(f"{spec.path}: file not found; make it with `qdot data make {spec.id}`")
        source = str(spec.path)
        ref_source = f"{source}'s root attributes"
        raw = d4rl.read_raw(spec.path)
        attrs = d4rl.read_attrs(spec.path)
        env = env_id or env or _env_attr(attrs.get("env_id"), source, "root attribute 'env_id'")
        env_from = "--env-id" if env_id else f"{source}: root attribute 'env_id'"
        if "ref_min_score" in attrs and "ref_max_score" in attrs:
            ref_min, ref_max = attrs["ref_min_score"], attrs["ref_max_score"]
        if env is not None:  # D4RL's limit for the evaluation environment, else the environment's own
            steps = registry.d4rl_episode_limit(env)
            if steps is None:
                steps = env_episode_limit(env)
        fallback = steps if env is not None else (steps or registry.LOCOMOTION_EPISODE_STEPS)
        t = d4rl.to_transitions(raw, prep, source, fallback)
    else:
        try:
            meta = minari.read_metadata(spec.path)
        except (AttributeError, TypeError) as err:  # valid JSON, but not an object
            raise DataError(f"{minari.data_path(spec.path) / 'metadata.json'}: expected a JSON object with "
                            f"env_spec: {d4rl._one_line(err)}") from None
        attrs = {k: v for k, v in meta.items() if isinstance(v, (str, int, float))}
        source = minari.source_path(minari.data_path(spec.path), meta.get("data_format", "hdf5"))
        ref_source = f"{minari.data_path(spec.path) / 'metadata.json'}"
        env = env_id or env or _env_attr(meta.get("env_id"), str(minari.data_path(spec.path) / "metadata.json"),
                                         "key 'env_spec.id'")
        env_from = "--env-id" if env_id else f"{minari.data_path(spec.path) / 'metadata.json'}: key 'env_spec.id'"
        ref_min = meta.get("ref_min_score", ref_min)
        ref_max = meta.get("ref_max_score", ref_max)
        try:
            t = minari.read_transitions(spec.path)
        except d4rl.H5_ERRORS as err:  # a damaged file that h5py opens but cannot read
            raise DataError(f"{source}: cannot be read (damaged or truncated file): {d4rl._one_line(err)}") from None
    ref_min, ref_max = _ref_scores(ref_min, ref_max, source)
    if id_or_path not in registry.known_ids():  # a path or a Minari id: the domain follows its env
        domain = registry.domain_of_env(env)
    score = registry.scoring(domain, env, (ref_min, ref_max), ref_scale, ref_source)
    if spec.env_id is not None and not env_id:
        env_from = f"dataset {spec.id}"
    try:
        if check_env and env is not None:
            check_env_match(t, env, source)
        check_transitions(t, source)
        bounds = action_bounds(env) if (check_env and env is not None) else (-1.0, 1.0)
    except EnvCreationError as err:  # name where the id came from: the option, or the file's key
        raise EnvCreationError(f"{env_from}: {err}") from None
    check_action_box(t, bounds, source, env if check_env else None)
    raw_rewards = t.rewards.copy()
    t = clip_actions(t, prep.clip_actions)
    t = transform_rewards(t, resolve_reward_transform(prep.reward_transform, domain), source)
    check_transitions(t, source)
    return Dataset(spec.id, spec.path, env, domain, ref_min, ref_max, steps, t, raw_rewards, attrs, score)
