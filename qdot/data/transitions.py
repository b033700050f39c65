"""The in-memory transition set every agent samples from, and its preprocessing.

Preprocessing follows IQL's reference code (``kostrikov/implicit_q_learning``, ``dataset_utils.py``)
on top of D4RL's ``qlearning_dataset`` semantics. Each step is a named field of
:class:`Preprocessing`, so a user can see and change it.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Optional

import numpy as np

from qdot.errors import DataError

#: IQL clips dataset actions to +-(1 - ACTION_CLIP_EPS) so that log-probabilities stay finite.
ACTION_CLIP_EPS = 1e-5
#: IQL's trajectory split: consecutive rows belong to one trajectory when obs[i+1] == next_obs[i].
TRAJECTORY_SPLIT_TOL = 1e-6
#: IQL scales locomotion rewards so that (max - min) trajectory return equals this.
LOCOMOTION_RETURN_RANGE = 1000.0
#: IQL shifts AntMaze rewards by this amount (0/1 rewards become -1/0).
ANTMAZE_REWARD_SHIFT = -1.0
#: CQL's authors' AntMaze script centres the 0/1 rewards as (r - 0.5) * 4 ("Center reward for
#: Ant-Maze", ``aviralkumar2907/CQL``, ``d4rl/examples/cql_antmaze_new.py``: -2/+2).
CQL_ANTMAZE_CENTRE, CQL_ANTMAZE_SCALE = 0.5, 4.0

#: Recipes, each a transform per domain (kitchen, and any domain not named: ``none``):
#:
#: * ``auto``: IQL's (``kostrikov/implicit_q_learning``): locomotion ``locomotion_scale``, AntMaze
#:   ``antmaze_shift``;
#: * ``td3bc``: TD3+BC's code (``sfujim/TD3_BC``) trains on the raw rewards; the TD3+BC paper has
#:   no AntMaze, where the IQL paper ran it, so AntMaze keeps IQL's shift;
#: * ``cql``: CQL's authors' code: raw rewards on Gym-MuJoCo (``cql_mujoco_new.py``), AntMaze
#:   ``antmaze_cql`` (``cql_antmaze_new.py``).
RECIPES = {
    "auto": {"locomotion": "locomotion_scale", "antmaze": "antmaze_shift"},
    "td3bc": {"antmaze": "antmaze_shift"},
    "cql": {"antmaze": "antmaze_cql"},
}

RewardTransform = Literal["default", "auto", "td3bc", "cql", "locomotion_scale", "antmaze_shift", "antmaze_cql",
                          "none"]


@dataclasses.dataclass(frozen=True)
class Preprocessing:
    """How a raw dataset becomes training transitions (defaults: IQL's reference behaviour)."""

    drop_timeouts: bool = True
    """Drop transitions that end in a time-out (D4RL ``qlearning_dataset``); they are not terminals."""
    next_obs_from_next_row: bool = True
    """D4RL files: take s' from the next row, as ``qlearning_dataset`` does, not ``next_observations``."""
    clip_actions: Optional[float] = 1.0 - ACTION_CLIP_EPS
    """Clip dataset actions to +-this value (IQL: 1 - 1e-5). ``None`` disables clipping."""
    reward_transform: RewardTransform = "default"
    """``default``: the algorithm's own recipe, filled in by the run config (``td3bc`` for td3bc,
    ``cql`` for cql, ``auto`` for the others; ``auto`` when read without an algorithm). A recipe
    picks by domain. ``auto`` (IQL's): locomotion -> ``locomotion_scale`` (x 1000 / (max - min
    trajectory return)), antmaze -> ``antmaze_shift`` (r - 1), kitchen -> ``none``. ``td3bc``:
    ``none``, antmaze ``antmaze_shift``. ``cql``: ``none``, antmaze ``antmaze_cql`` ((r - 0.5) x 4).
    Or one transform for every domain."""


@dataclasses.dataclass
class Transitions:
    """Flat arrays of transitions (s, a, r, s', mask) plus IQL's trajectory-end flags."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    masks: np.ndarray
    next_observations: np.ndarray
    dones_float: np.ndarray
    """1 where a trajectory ends at this transition (terminal, or s'[i] != s[i+1], or last row)."""

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.actions.shape[1])

    def trajectory_bounds(self) -> list[tuple[int, int]]:
        """[start, end) row ranges of trajectories, split on ``dones_float``."""
        ends = np.flatnonzero(self.dones_float > 0.5) + 1
        starts = np.concatenate([[0], ends[:-1]])
        return [(int(s), int(e)) for s, e in zip(starts, ends) if e > s]

    def trajectory_returns(self, rewards: Optional[np.ndarray] = None) -> np.ndarray:
        r = self.rewards if rewards is None else rewards
        return np.array([r[s:e].sum() for s, e in self.trajectory_bounds()], dtype=np.float64)


def compute_dones_float(observations, next_observations, terminals) -> np.ndarray:
    """IQL's trajectory ends: terminal, or the next row does not continue this one, or the last row."""
    n = len(terminals)
    dones = np.zeros(n, dtype=np.float32)
    if n == 0:
        return dones
    gap = np.linalg.norm(observations[1:] - next_observations[:-1], axis=-1) > TRAJECTORY_SPLIT_TOL
    dones[:-1] = np.logical_or(gap, terminals[:-1] > 0.5)
    dones[-1] = 1.0
    return dones


def resolve_reward_transform(transform: RewardTransform, domain: str) -> str:
    """The transform a recipe (:data:`RECIPES`; ``default`` read as ``auto``) applies in ``domain``;
    a transform is itself."""
    recipe = "auto" if transform == "default" else transform
    if recipe in RECIPES:
        return RECIPES[recipe].get(domain, "none")
    return transform


def transform_rewards(t: Transitions, transform: str, source: str) -> Transitions:
    """Apply one reward transform (IQL's locomotion scale or AntMaze shift, CQL's AntMaze centring,
    or nothing)."""
    if transform == "none":
        return t
    if transform == "antmaze_cql":
        return dataclasses.replace(t, rewards=((t.rewards - CQL_ANTMAZE_CENTRE) * CQL_ANTMAZE_SCALE).astype(np.float32))
    if transform == "antmaze_shift":
        return dataclasses.replace(t, rewards=(t.rewards + ANTMAZE_REWARD_SHIFT).astype(np.float32))
    if transform == "locomotion_scale":
        returns = t.trajectory_returns()
        spread = float(returns.max() - returns.min())
        if not np.isfinite(spread) or spread <= 0.0:
            raise DataError(
                f"{source}: key 'rewards': locomotion reward scaling needs trajectories with different "
                f"returns, but max - min trajectory return is {spread}; pass --reward-transform none"
            )
        scale = LOCOMOTION_RETURN_RANGE / spread
        return dataclasses.replace(t, rewards=(t.rewards * scale).astype(np.float32))
    raise DataError(f"{source}: unknown reward transform {transform!r}")


def clip_actions(t: Transitions, limit: Optional[float]) -> Transitions:
    if limit is None:
        return t
    return dataclasses.replace(t, actions=np.clip(t.actions, -limit, limit).astype(np.float32))


#: Largest magnitude a value may have: training arrays are float32.
FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_finite(arrays: dict, source: str) -> None:
    """Every value finite, and within float32's range (the arrays are trained on as float32)."""
    for key, arr in arrays.items():
        if np.asarray(arr).dtype.kind not in "fiub":
            raise DataError(f"{source}: key '{key}': expected numbers, found dtype {np.asarray(arr).dtype}")
        bad = ~np.isfinite(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise DataError(
                f"{source}: key '{key}': expected finite values, found {int(bad.sum())} NaN/inf "
                f"(first at row {row})"
            )
        if np.asarray(arr).dtype.itemsize > 4 and np.asarray(arr).dtype.kind == "f":
            big = np.abs(arr) > FLOAT32_MAX
            if big.any():
                row = int(np.argwhere(big)[0][0])
                raise DataError(
                    f"{source}: key '{key}': expected values within float32's range (|x| <= "
                    f"{FLOAT32_MAX:.3g}), found {int(big.sum())} beyond it (first at row {row})"
                )


def check_lengths(arrays: dict, source: str, n: Optional[int] = None) -> int:
    lengths = {k: int(v.shape[0]) for k, v in arrays.items()}
    n = n if n is not None else next(iter(lengths.values()))
    for key, length in lengths.items():
        if length != n:
            raise DataError(
                f"{source}: key '{key}': expected {n} rows (like the other arrays), found {length}; "
                f"lengths are {lengths}"
            )
    return n
