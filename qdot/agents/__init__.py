"""Agents, one module per algorithm. Each exposes ``Config``, ``PRESETS``,
``create(config, obs_dim, act_dim, seed, total_steps)``, a pure ``update(agent, batch)`` and
``act(agent, observations)``. Optional hooks: ``fit_data(agent, transitions)`` (dataset statistics,
TD3+BC) and ``select_transitions(transitions, raw_rewards, config)`` (10%BC)."""

from qdot.agents import advw, bc, iql, pbc, qdot, td3bc

ALGOS = {"qdot": qdot, "iql": iql, "advw": advw, "bc": bc, "pbc": pbc, "td3bc": td3bc}


def get(name: str):
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {', '.join(ALGOS)})")
    return ALGOS[name]
