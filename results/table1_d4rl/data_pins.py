"""Keep each dataset's row of Table 1 on one file: the datasets a sweep of ``run.sh`` may train on here.

    python results/table1_d4rl/data_pins.py filter DATASET[,DATASET...] [--pins F] [--data-dir D] [--check-only]

The d4rl recipe's medium and expert files (and medium-expert) come out with other bytes on another CPU
class (``docs/datasets.md``), so a row begun on one machine and continued on a machine of another class
would mix two files under one dataset id, and the pairs (IQL's and Q-DOT's shared critic) would no longer
share their data. (``qdot data make --portable``, the default since 2026-12-25, and ``run.sh``, which runs this
script with YNNPACK's fusions off, make the x86_64-avx2 bytes on either class; halfcheetah-medium's row stays on
the x86_64-avx512 file it began on, ``--no-portable``'s.) ``data_pins.json`` (next to this script, committed) pins each dataset to the file its
runs train on:

* ``sha256``: the file's content hash (``qdot.data.digest``, as each run's ``config.json`` records it);
  the file here must have it;
* ``cpu_class`` without ``sha256``: rows begun before runs recorded their data's hash; the machine
  here must be of that class (``qdot.training.provenance.cpu_class``), and the first use here then pins
  the file's hash;
* a dataset without a pin is pinned to this machine's file at its first use (the file is made first
  when missing, as ``qdot train`` would).

``filter`` prints the comma-separated datasets that may run here (nothing when none) and, on stderr, one
line per dataset refused, naming the pin, what it expects and what this machine has. ``--check-only``
pins nothing (``run.sh``'s DRY mode). Exit status 0, or 2 on bad arguments or an unreadable pins file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PINS = HERE / "data_pins.json"


def load(path: Path) -> dict:
    if not path.exists():
        return {}
    try:
        pins = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SystemExit(f"data_pins.py: {path}: not readable JSON: {err}") from None
    if not isinstance(pins, dict) or not all(isinstance(v, dict) for v in pins.values()):
        raise SystemExit(f"data_pins.py: {path}: expected an object of dataset id -> pin object")
    return pins


def decide(pin: dict | None, cls: str, sha: str | None) -> str | None:
    """Why a dataset may not run here (None: it may). ``sha`` is the local file's hash (None: not made)."""
    if not pin:
        return None
    if pin.get("sha256"):
        if sha != pin["sha256"]:
            return (f"pinned to the file with sha256 {pin['sha256'][:16]}... (made on {pin.get('cpu_class', '?')}); "
                    f"this machine's ({cls}) has {str(sha)[:16]}...")
        return None
    if pin.get("cpu_class") and pin["cpu_class"] != cls:
        return (f"its row was begun on an {pin['cpu_class']} machine's file, before runs recorded their data's "
                f"hash; this machine is {cls} and makes other bytes")
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="data_pins.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("command", choices=["filter"])
    ap.add_argument("datasets", help="comma-separated dataset ids")
    ap.add_argument("--pins", type=Path, default=PINS)
    ap.add_argument("--data-dir", type=Path, default=None, help="QDOT_DATA_DIR (default: qdot's)")
    ap.add_argument("--check-only", action="store_true", help="pin nothing")
    args = ap.parse_args(argv)
    import os

    if args.data_dir is not None:
        os.environ["QDOT_DATA_DIR"] = str(args.data_dir)
    from qdot.data import registry
    from qdot.data.digest import content_sha256
    from qdot.training.provenance import cpu_class

    import fcntl

    lock = open(str(args.pins) + ".lock", "a")  # two sweeps (one per core) may pin at once
    fcntl.flock(lock, fcntl.LOCK_EX)
    pins = load(args.pins)
    cls = cpu_class()
    allowed, changed = [], False
    for ds in [d for d in args.datasets.split(",") if d]:
        path = registry.resolve(ds).path
        why = decide(pins.get(ds), cls, None) if not (pins.get(ds) or {}).get("sha256") else None
        if why:  # another class's row: refused before any data are made
            print(f"data_pins: {ds}: skipped: {why} ({args.pins.name})", file=sys.stderr)
            continue
        if not path.exists() and not args.check_only:
            from qdot.behaviour import make

            make.make_dataset(ds)
        sha = content_sha256(path) if path.exists() else None
        why = decide(pins.get(ds), cls, sha)
        if why:
            print(f"data_pins: {ds}: skipped: {why} ({args.pins.name})", file=sys.stderr)
            continue
        allowed.append(ds)
        if sha and not (pins.get(ds) or {}).get("sha256") and not args.check_only:
            pins[ds] = {**(pins.get(ds) or {}), "sha256": sha, "cpu_class": cls}
            changed = True
    if changed:
        tmp = args.pins.with_suffix(".tmp")
        tmp.write_text(json.dumps(dict(sorted(pins.items())), indent=2) + "\n")
        tmp.replace(args.pins)
    print(",".join(allowed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
