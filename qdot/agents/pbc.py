"""10%BC: behaviour cloning on the trajectories whose return is in the top 10% (the paper's
10%BC baseline, after Chen et al. 2021, Decision Transformer).

Trajectories are split as IQL does (``Transitions.dones_float``) and ranked by their return in the
raw (untransformed) rewards; whole trajectories are kept, best first, until at least
``top_fraction`` of the trajectories are kept. The agent, its presets and its update are BC's
(:mod:`qdot.agents.bc`); the registry pairs them with :func:`select_transitions`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from qdot.agents import bc
from qdot.data.transitions import Transitions


@dataclasses.dataclass(frozen=True)
class PBCConfig(bc.BCConfig):
    """10%BC hyperparameters."""

    top_fraction: float = 0.1
    """Fraction of trajectories (by return, best first) that are cloned."""


def select_transitions(t: Transitions, raw_rewards: np.ndarray, config: PBCConfig) -> Transitions:
    bounds = t.trajectory_bounds()
    returns = np.array([raw_rewards[s:e].sum() for s, e in bounds])
    n_keep = max(1, int(np.ceil(config.top_fraction * len(bounds))))
    best = np.argsort(-returns, kind="stable")[:n_keep]
    rows = np.concatenate([np.arange(*bounds[i]) for i in sorted(best)])
    return Transitions(**{f.name: getattr(t, f.name)[rows] for f in dataclasses.fields(t)})
