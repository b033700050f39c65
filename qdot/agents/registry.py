"""The offline algorithms qdot trains, as one explicit table.

Every algorithm is an :class:`Algorithm`: its config class and per-domain presets, and the three
functions every agent has,

* ``create(config, obs_dim, act_dim, seed, total_steps) -> agent`` (a pytree),
* ``update(agent, batch) -> (agent, metrics)`` (pure; the compiled loop scans it),
* ``act(agent, observations) -> actions`` (deterministic, in [-1, 1]),

and the optional hooks, declared here (``None`` when the algorithm has none) rather than probed:

* ``fit_data(agent, transitions) -> agent``: dataset statistics (TD3+BC's observation normalisation);
* ``select_transitions(transitions, raw_rewards, config) -> transitions``: the data trained on (10%BC);
* ``resolve_config(config, total_steps) -> config``: settings that depend on the run's length
  (AdvW's warm-up), fixed before config.json is written;
* ``transport(agent, observations, actions) -> T(s, a)``: the transport map (Q-DOT).

SAC is not here: it is the behaviour stage's online agent (:mod:`qdot.behaviour.sac`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Optional

from qdot.agents import advw, bc, iql, pbc, qdot, td3bc


@dataclasses.dataclass(frozen=True)
class Algorithm:
    name: str
    config_cls: type
    presets: Mapping[str, dict]
    create: Callable[..., Any]
    update: Callable[..., Any]
    act: Callable[..., Any]
    fit_data: Optional[Callable[..., Any]] = None
    select_transitions: Optional[Callable[..., Any]] = None
    resolve_config: Optional[Callable[..., Any]] = None
    transport: Optional[Callable[..., Any]] = None

    def preset(self, domain: str, **overrides):
        """The config with the domain's preset (none for an unknown domain) and ``overrides`` applied."""
        return dataclasses.replace(self.config_cls(), **{**self.presets.get(domain, {}), **overrides})


ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (
    # Q-DOT acts like IQL: tanh of the Gaussian policy's mean
    Algorithm("qdot", qdot.QDOTConfig, qdot.PRESETS, qdot.create, qdot.update, iql.act,
              transport=qdot.transport_actions),
    Algorithm("iql", iql.IQLConfig, iql.PRESETS, iql.create, iql.update, iql.act),
    Algorithm("advw", advw.AdvWConfig, advw.PRESETS, advw.create, advw.update, advw.act,
              resolve_config=advw.resolve_config),
    Algorithm("bc", bc.BCConfig, bc.PRESETS, bc.create, bc.update, bc.act),
    # 10%BC is behaviour cloning on the selected trajectories
    Algorithm("pbc", pbc.PBCConfig, bc.PRESETS, bc.create, bc.update, bc.act,
              select_transitions=pbc.select_transitions),
    Algorithm("td3bc", td3bc.TD3BCConfig, td3bc.PRESETS, td3bc.create, td3bc.update, td3bc.act,
              fit_data=td3bc.fit_data),
)}


def get(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {', '.join(ALGORITHMS)})")
    return ALGORITHMS[name]
