"""One entry point from a dataset id or path to preprocessed training transitions."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import numpy as np

from qdot.data import d4rl, minari, registry
from qdot.data.transitions import (
    DataError,
    Preprocessing,
    Transitions,
    clip_actions,
    resolve_reward_transform,
    transform_rewards,
)


@dataclasses.dataclass
class Dataset:
    """Preprocessed transitions plus what evaluation needs (environment, reference returns)."""

    id: str
    path: Path
    env_id: Optional[str]
    domain: str
    ref_min: Optional[float]
    ref_max: Optional[float]
    max_episode_steps: int
    transitions: Transitions
    raw_rewards: np.ndarray
    """Rewards before the reward transform (for return statistics)."""
    attrs: dict

    def normalize(self, returns):
        """D4RL normalised score: 100 * (R - R_random) / (R_expert - R_random)."""
        if self.ref_min is None or self.ref_max is None:
            return None
        return 100.0 * (np.asarray(returns, dtype=np.float64) - self.ref_min) / (self.ref_max - self.ref_min)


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


def load_dataset(id_or_path: str, prep: Preprocessing = Preprocessing(), data_dir=None,
                 env_id: Optional[str] = None, check_env: bool = True) -> Dataset:
    """Read, validate and preprocess a dataset (D4RL file, generated file or Minari directory)."""
    spec = registry.resolve(id_or_path, data_dir)
    ref_min, ref_max, env, domain, attrs = spec.ref_min, spec.ref_max, spec.env_id, spec.domain, {}
    if spec.format == "d4rl":
        if spec.generated and not spec.path.exists():
            raise DataError(f"{spec.path}: file not found; make it with `qdot data make {spec.id}`")
        raw = d4rl.read_raw(spec.path)
        attrs = d4rl.read_attrs(spec.path)
        env = env or attrs.get("env_id") or env
        if "ref_min_score" in attrs and "ref_max_score" in attrs:
            ref_min, ref_max = float(attrs["ref_min_score"]), float(attrs["ref_max_score"])
        t = d4rl.to_transitions(raw, prep, str(spec.path), spec.max_episode_steps)
        source = str(spec.path)
    else:
        meta = minari.read_metadata(spec.path)
        attrs = {k: v for k, v in meta.items() if isinstance(v, (str, int, float))}
        env = env or meta.get("env_id")
        ref_min = meta.get("ref_min_score", ref_min)
        ref_max = meta.get("ref_max_score", ref_max)
        t = minari.read_transitions(spec.path)
        source = str(minari.data_path(spec.path) / "main_data.hdf5")
    if spec.id not in registry.known_ids():  # a path or a Minari id: the domain follows its env
        domain = registry.domain_of_env(env)
    if check_env and env is not None:
        check_env_match(t, env, source)
    raw_rewards = t.rewards.copy()
    t = clip_actions(t, prep.clip_actions)
    t = transform_rewards(t, resolve_reward_transform(prep.reward_transform, domain), source)
    return Dataset(spec.id, spec.path, env, domain, ref_min, ref_max, spec.max_episode_steps, t,
                   raw_rewards, attrs)
