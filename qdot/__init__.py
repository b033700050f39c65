"""qdot: offline RL with Wasserstein regularisation through optimal-transport maps (Q-DOT).

Layout (errors, envs -> data -> networks -> agents -> behaviour | training -> experiments -> command;
docs/ARCHITECTURE.md says what each layer may import):

* :mod:`qdot.envs`        environments with flat observations, and every rollout (``envs.rollout``).
* :mod:`qdot.data`        readers (D4RL HDF5, Minari), preprocessing, the dataset registry.
* :mod:`qdot.networks`    MLPs, critics, policies, convex potentials (ICNN, PICNN).
* :mod:`qdot.agents`      one module per offline algorithm and the algorithm registry.
* :mod:`qdot.behaviour`   SAC behaviour policies, shipping them, making the generated datasets.
* :mod:`qdot.training`    the compiled training loop, evaluation, run directories, the run API.
* :mod:`qdot.experiments` sweeps, tables, statistics, figures.
* :mod:`qdot.cli`         the ``qdot`` command.
"""

from qdot._version import __version__


def load_run(workdir):
    """Load a finished or partial run directory; see :func:`qdot.training.api.load_run`."""
    from qdot.training.api import load_run as _load_run

    return _load_run(workdir)


__all__ = ["__version__", "load_run"]
