"""qdot's own errors. ``qdot`` (the command) prints any of them as one ``qdot: error:`` line and
exits with status 2, without a traceback; the message names the file or option, the key and what
was expected.

* :class:`QdotError`       the base class (``except QdotError`` catches every refusal);
* :class:`ConfigError`     a bad option or argument (``--steps 0``, ``--seeds 0,0``, ...);
* :class:`DataError`       bad dataset or run-directory input;
* :class:`EnvCreationError` (a DataError) an environment id Gymnasium cannot make;
* :class:`DivergenceError` training produced non-finite losses or parameters;
* :class:`ResourceError`   the sizes asked for do not fit in the machine's memory.

This module imports nothing from qdot, so every layer can use it.
"""

from __future__ import annotations

import contextlib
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


class ResourceError(QdotError):
    """The program asked for (batch, widths, context, seeds) does not fit in memory; a run that had
    trained nothing yet leaves no directory, one that had keeps its last checkpoint."""


def is_out_of_memory(err: BaseException) -> bool:
    """XLA's allocation failure (``RESOURCE_EXHAUSTED``), told apart from every other runtime error
    by name and message, so that this module still imports nothing (not even jax)."""
    return type(err).__name__ in ("JaxRuntimeError", "XlaRuntimeError") and "RESOURCE_EXHAUSTED" in str(err)


def out_of_memory_error(err: BaseException, what: str, sizes: str) -> ResourceError:
    """One line for an allocation failure: what ran out, XLA's first line, and the options that size it."""
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return ResourceError(f"{what}: out of memory ({first}); expected sizes that fit this machine: lower {sizes}")


def require(module: str, extra: str = "experiments", what: str = ""):
    """Import an optional dependency, or raise a :class:`QdotError` naming the extra to install.

    The one helper for optional packages (plots, Ray, loggers, export, check)."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        who = f"{what} needs" if what else "this needs"
        raise QdotError(f"{who} the Python package '{module.split('.')[0]}', which cannot be imported ({err}); "
                        f"install it with pip install 'qdot[{extra}]'") from None


@contextlib.contextmanager
def writing(what: str):
    """Raise an operating-system failure inside the block (a folder that cannot be made, a full or
    read-only disk) as one :class:`ConfigError` line: ``<what>: cannot be written (<error>)``."""
    try:
        yield
    except OSError as err:
        raise ConfigError(f"{what}: cannot be written ({type(err).__name__}: {err})") from None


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

