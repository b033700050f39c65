#!/usr/bin/env bash
# Fill benchmarks/wheels/ (ignored by git) with the wheels that qdot needs beyond a GPU machine's image,
# so that benchmarks/gpu.sh can install them there without a network:
#
#     bash benchmarks/gpu_wheels.sh            # on a machine with PyPI access, from the repository root
#
# then carry benchmarks/wheels to the GPU machine with the working tree (the device tool's `carry`).
# The image (benchmarks/gpu.sh's target) has Python 3.12 with JAX (CUDA), Flax, Optax, NumPy, SciPy,
# h5py, matplotlib, rich, diffrax, equinox, lineax and jaxtyping; qdot needs these on top. The versions
# are the ones qdot is tested with; all are pure-Python wheels. MuJoCo is not carried: gpu.sh measures
# training steps only, and qdot imports MuJoCo only when an environment is made.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=${1:-benchmarks/wheels}
mkdir -p "$DEST"
PURE=("ott-jax==0.6.0" "jaxopt==0.8.5" "gymnasium==1.4.0" "farama-notifications==0.0.6" "tyro==1.0.17"
      "docstring-parser==0.18.0" "typeguard==4.7.0")
python3 -m pip download --quiet --no-deps --only-binary=:all: --dest "$DEST" "${PURE[@]}"
ls -l "$DEST"
du -sh "$DEST"
