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
* ``transport(agent, observations, actions) -> T(s, a)``: the transport map (Q-DOT);
* ``batch_kind``: what ``update`` trains on: ``"transitions"`` (rows drawn uniformly,
  ``training.loop.sample_batch``; every algorithm but DT) or ``"windows"`` (``config.context_len``
  consecutive steps of one trajectory with returns-to-go, timesteps and a padding mask,
  ``training.loop.sample_windows``: DT);
* ``resolve_data(config, dataset) -> config``: settings that depend on the dataset (DT's target
  return, from the evaluation environment), fixed before config.json is written;
* ``init_context(agent, n) -> context`` and ``step_context(agent, context, obs, prev_rewards) ->
  (context, actions)``: a policy with a memory of its episode (DT's last K steps); evaluation then
  keeps one context per episode instead of calling ``act`` (``envs.rollout.StatefulPolicy``);
* ``batch_size``: the default of ``--batch-size`` (256, IQL's; DT: 64 windows);
* ``reward_transform``: the reward recipe of ``--reward-transform default``
  (:data:`qdot.data.transitions.RECIPES`): the preprocessing of the algorithm's own reference code.
  ``auto`` (IQL's) for Q-DOT, IQL and AdvW, whose value learning is IQL's; ``td3bc`` and ``cql``
  (raw locomotion rewards) for TD3+BC and CQL. BC, 10%BC and DT do not train on the transformed
  rewards (10%BC ranks and DT conditions on the raw returns), so their ``auto`` has no effect.

SAC is not here: it is the behaviour stage's online agent (:mod:`qdot.behaviour.sac`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Optional

from qdot.agents import advw, bc, cql, dt, iql, pbc, qdot, td3bc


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
    batch_kind: str = "transitions"
    resolve_data: Optional[Callable[..., Any]] = None
    init_context: Optional[Callable[..., Any]] = None
    step_context: Optional[Callable[..., Any]] = None
    batch_size: int = 256
    reward_transform: str = "auto"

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
    # TD3+BC and CQL train on the rewards their own code does (raw on locomotion)
    Algorithm("td3bc", td3bc.TD3BCConfig, td3bc.PRESETS, td3bc.create, td3bc.update, td3bc.act,
              fit_data=td3bc.fit_data, reward_transform="td3bc"),
    Algorithm("cql", cql.CQLConfig, cql.PRESETS, cql.create, cql.update, cql.act, reward_transform="cql"),
    # DT trains on trajectory windows and acts with a context of its episode's last K steps
    Algorithm("dt", dt.DTConfig, dt.PRESETS, dt.create, dt.update, dt.act, fit_data=dt.fit_data,
              batch_kind="windows", resolve_data=dt.resolve_data, init_context=dt.init_context,
              step_context=dt.step_context, batch_size=64),
)}


def get(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {', '.join(ALGORITHMS)})")
    return ALGORITHMS[name]
