"""Agents, one module per offline algorithm, each a pytree with a pure ``update(agent, batch)``.

The algorithms are listed, with their config class, presets, functions and optional hooks, in
:mod:`qdot.agents.registry`; ``agents.get(name)`` returns one :class:`~qdot.agents.registry.Algorithm`."""

from qdot.agents.registry import ALGORITHMS, Algorithm, get

__all__ = ["ALGORITHMS", "Algorithm", "get"]
