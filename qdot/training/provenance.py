"""Where a run came from: qdot's version, the git commit of the source (``-dirty`` with uncommitted
changes to tracked files), the command line and the machine. Recorded in config.json and final.json."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Optional

from qdot._version import __version__


def git_commit(where: Path = Path(__file__).resolve().parent) -> str:
    """The commit of the source tree holding ``where`` (``unknown`` outside a git checkout)."""
    try:
        commit = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
        dirty = bool(subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "unknown", False
    return commit + ("-dirty" if dirty else "")


#: The packages whose versions decide a run's numbers (constraints.txt pins them): recorded with it.
PACKAGES = ("jax", "jaxlib", "numpy", "mujoco", "gymnasium", "flax", "optax", "ott-jax", "h5py")


def package_versions() -> dict:
    """Installed version of each of PACKAGES (None where one is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict:
    import jax

    return {"host": platform.node(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "jax_backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "jax": jax.__version__,
            "packages": package_versions()}


def provenance(command: Optional[str] = None) -> dict:
    return {"qdot_version": __version__, "commit": git_commit(),
            "command": command or " ".join(sys.argv), "machine": machine()}
