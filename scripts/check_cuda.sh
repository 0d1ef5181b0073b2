#!/usr/bin/env bash
# Compiles the `cuda` cargo feature without a GPU or a system CUDA install:
# candle's CUDA backend (its build script compiles the CUDA kernels with
# nvcc) and every pqm crate against it, `cargo check --features cuda`.
#
# nvcc comes from NVIDIA's PyPI wheels (CUDA 13.0: nvcc, nvvm, crt, runtime
# headers, cccl), unpacked once into .deps/cuda; nothing is installed
# system-wide. The check does not link (linking needs the driver's
# libcuda.so) and does not run anything on a GPU: it shows that the
# `--features cuda` build compiles. Slow: about an hour of one core
# (candle's gguf/moe kernels), hence not part of CI.
#
#   scripts/check_cuda.sh                 # compute capability 9.0 (H100/H200)
#   CUDA_COMPUTE_CAP=80 scripts/check_cuda.sh
set -euo pipefail
cd "$(dirname "$0")/.."

cuda=.deps/cuda
root="$cuda/nvidia/cu13"
if [ ! -x "$root/bin/nvcc" ] || [ ! -x "$root/nvvm/bin/cicc" ]; then
    echo "check_cuda: fetching the CUDA 13.0 compiler wheels into $cuda"
    mkdir -p "$cuda/wheels"
    python3 -m pip download --quiet --no-deps -d "$cuda/wheels" \
        nvidia-cuda-nvcc==13.0.88 nvidia-nvvm==13.0.88 nvidia-cuda-crt==13.0.88 \
        nvidia-cuda-runtime==13.0.96 nvidia-cuda-cccl==13.0.85
    for w in "$cuda"/wheels/*.whl; do
        python3 -m zipfile -e "$w" "$cuda"
    done
    # Wheels do not keep the executable bit.
    chmod +x "$root"/bin/* "$root/nvvm/bin/cicc"
fi
export PATH="$PWD/$root/bin:$PATH"
export CUDA_HOME="$PWD/$root"
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
nvcc --version | tail -n 2
# Its own target folder: the CPU build's artefacts are left alone.
CARGO_TARGET_DIR=target/cuda-check cargo check --locked -p pqm_cli --features cuda --all-targets
echo "check_cuda: the cuda feature compiles (CUDA $(nvcc --version | grep -o 'release [0-9.]*' | cut -d' ' -f2), compute capability $CUDA_COMPUTE_CAP)"
