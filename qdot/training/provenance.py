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


def cpu_class() -> str:
    """The CPU class whose XLA numerics a run's bits belong to: the architecture and its widest vector
    extension (``x86_64-avx512``, ``x86_64-avx2``, ...). XLA's CPU code differs between classes, so the
    same program on the same data rounds differently, and the generated datasets whose rollouts call a
    batched policy (the d4rl recipe's medium and expert) come out different too: two runs share their
    bits (a resume, IQL's and Q-DOT's shared critic) only within one class. ``tests/golden.json``
    records the golden hashes per class."""
    flags = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    ext = next((e for e in ("avx512f", "avx2", "avx", "sse4_2", "asimd", "sve") if e in flags), None)
    return platform.machine() + (f"-{ext.removesuffix('f')}" if ext else "")


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU model within its class, ``vendor-family-model`` from ``/proc/cpuinfo`` (``AuthenticAMD-26-2``;
    empty where the file does not say). Two machines of one :func:`cpu_class` can still round differently
    (seen on 2026-12-24: an AMD family-26 x86_64-avx512 machine's fresh runs and golden agent hashes differ
    from the first x86_64-avx512 machine's, while its generated data, and runs resumed on it, agree), so
    ``tests/golden.json`` records agent hashes per model where a model's differ from its class's."""
    fields = {}
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("vendor_id", "cpu family", "model") and key not in fields:
                fields[key] = value.strip()
            if not line.strip() and fields:
                break
    except OSError:
        return ""
    return "-".join(fields[k] for k in ("vendor_id", "cpu family", "model") if fields.get(k))


def niceness() -> Optional[int]:
    """This process's scheduling priority (``nice``; 0 is the default, 19 the lowest), or None where
    the platform has none. A run's speed depends on it: Ray's workers, for one, run at 15 unless told."""
    return os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else None


def machine() -> dict:
    """The machine a run trained on: host, CPU class and model (whose XLA numerics its bits are), CPU
    count, niceness, JAX backend and devices, and the versions of the packages that shape a result."""
    import jax

    return {"host": platform.node(), "processor": platform.processor() or platform.machine(),
            "cpu_class": cpu_class(), "cpu_model": cpu_model(), "cpus": os.cpu_count(),
            "niceness": niceness(), "jax_backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "jax": jax.__version__,
            "packages": package_versions()}


def provenance(command: Optional[str] = None) -> dict:
    return {"qdot_version": __version__, "commit": git_commit(),
            "command": command or " ".join(sys.argv), "machine": machine()}
