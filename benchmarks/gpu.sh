#!/usr/bin/env bash
# Issue 14's GPU run in one command (at most 10 minutes), from the repository root of a GPU machine:
#
#     bash benchmarks/gpu.sh                  # writes benchmarks/results/gpu.{json,md}
#     DRY_RUN=1 bash benchmarks/gpu.sh        # the same code on the CPU with tiny timings (output in /tmp)
#
# The GPU machine has JAX (CUDA), Flax and Optax but no network: the other packages qdot needs come
# as wheels carried with the working tree in benchmarks/wheels/ (or WHEELS=<folder>), made beforehand
# on a machine with PyPI access by `bash benchmarks/gpu_wheels.sh`. With the device tool, carry
# benchmarks/wheels. Extra arguments go to benchmarks/gpu.py (e.g. --budget-s 400).
set -euo pipefail
cd "$(dirname "$0")/.."
WHEELS=${WHEELS:-benchmarks/wheels}
PY=${PYTHON:-python3}
# install what is missing (nothing, where the packages are already there, as in the CPU venv)
if ! "$PY" -c "import ott, jaxopt, gymnasium, tyro" 2>/dev/null; then
  ls "$WHEELS"/*.whl >/dev/null 2>&1 || { echo "no wheels in $WHEELS: run benchmarks/gpu_wheels.sh first" >&2; exit 2; }
  "$PY" -m pip install --quiet --no-index --no-deps --find-links "$WHEELS" "$WHEELS"/*.whl
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
"$PY" -c "import jax; print('jax', jax.__version__, jax.devices())"
if [ -n "${DRY_RUN:-}" ]; then
  exec timeout 590 "$PY" benchmarks/gpu.py --dry-run "$@"
fi
exec timeout 590 "$PY" benchmarks/gpu.py "$@"
