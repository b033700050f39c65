"""qdot: offline RL with Wasserstein regularisation through optimal-transport maps (Q-DOT).

Layout (data -> networks -> agents -> training and evaluation -> experiments):

* :mod:`qdot.data`      readers (D4RL HDF5, Minari), preprocessing, dataset registry, generation.
* :mod:`qdot.networks`  MLPs, critics, Gaussian policy, convex potentials (ICNN, PICNN).
* :mod:`qdot.agents`    one file per algorithm (IQL, Q-DOT), each a pytree with a pure ``update``.
* :mod:`qdot.training`  the compiled training loop, evaluation in MuJoCo, run directories.
* :mod:`qdot.cli`       the ``qdot`` command.
"""

from qdot._version import __version__


def load_run(workdir):
    """Load a finished or partial run directory; see :func:`qdot.training.api.load_run`."""
    from qdot.training.api import load_run as _load_run

    return _load_run(workdir)


__all__ = ["__version__", "load_run"]
