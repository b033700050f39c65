"""qdot's own errors. ``qdot`` (the command) prints any of them as one ``qdot: error:`` line and
exits with status 2, without a traceback; the message names the file or option, the key and what
was expected.

* :class:`QdotError`       the base class (``except QdotError`` catches every refusal);
* :class:`ConfigError`     a bad option or argument (``--steps 0``, ``--seeds 0,0``, ...);
* :class:`DataError`       bad dataset or run-directory input;
* :class:`EnvCreationError` (a DataError) an environment id Gymnasium cannot make;
* :class:`DivergenceError` training produced non-finite losses or parameters.

This module imports nothing from qdot, so every layer can use it.
"""

from __future__ import annotations

import importlib


class QdotError(Exception):
    """An input qdot refuses. The message names the file or option, the key and what was expected."""


class DataError(QdotError):
    """Bad dataset input. The message names the file, the key and what was expected."""


class EnvCreationError(DataError):
    """An environment id that cannot be made. Raised by ``qdot.envs.make_env``; the dataset loader
    adds where the id came from (the option, or the file's attribute or metadata key)."""


class ConfigError(QdotError):
    """A bad command-line option or configuration value."""


class DivergenceError(QdotError):
    """Training became non-finite; the last finite checkpoint is kept."""


def require(module: str, extra: str = "experiments", what: str = ""):
    """Import an optional dependency, or raise a :class:`QdotError` naming the extra to install.

    The one helper for optional packages (plots, Ray, loggers, export, check)."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        who = f"{what} needs" if what else "this needs"
        raise QdotError(f"{who} the Python package '{module.split('.')[0]}', which cannot be imported ({err}); "
                        f"install it with pip install 'qdot[{extra}]'") from None


def refuse_file_in_the_way(path, what: str, expected: str, error: type = None) -> None:
    """Refuse a folder path that is, or lies under, a file: ``<what>: <file> is a file (expected <expected>)``.
    The one check for --workdir, --root and the data folder (nothing could be made under a file)."""
    from pathlib import Path

    path = Path(path)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise (error or ConfigError)(f"{what}: {p} is a file (expected {expected})")
            return

