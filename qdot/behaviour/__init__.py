"""The behaviour-policy stage: online SAC, choosing and shipping its policies, making datasets.

* :mod:`qdot.behaviour.sac`      the SAC agent (Haarnoja et al. 2018) with Stable-Baselines3's defaults;
* :mod:`qdot.behaviour.train`    SAC training with exact resume (``python -m qdot.behaviour.train``);
* :mod:`qdot.behaviour.ship`     choosing expert / medium and shipping them (``python -m qdot.behaviour.ship``);
* :mod:`qdot.behaviour.shipped`  reading the shipped policies (``policies/<env_id>/``), reference returns;
* :mod:`qdot.behaviour.make`     the generated datasets (``qdot data make``), made on first use by ``qdot train``.

This package sits beside training: it imports errors, envs, data, networks and agents (``agents.common``),
and neither it nor training imports the other.
"""
