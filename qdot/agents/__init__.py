"""Agents, one module per algorithm. Each exposes ``Config``, ``PRESETS``,
``create(config, obs_dim, act_dim, seed, total_steps)``, a pure ``update(agent, batch)`` and
``act(agent, observations)``."""

from qdot.agents import iql, qdot

ALGOS = {"iql": iql, "qdot": qdot}


def get(name: str):
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {', '.join(ALGOS)})")
    return ALGOS[name]
