#!/usr/bin/env bash
# Training-step benchmark: candle (pqm) vs PyTorch CPU, same work, same run.
# Installs PyTorch into .venv-bench on first use (several GB; the test
# command never does). Prints one line per measurement and the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
if ! .venv-bench/bin/python -c 'import torch, numpy' 2>/dev/null; then
    python3 -m venv .venv-bench
    .venv-bench/bin/pip install -q torch numpy
fi
steps="${STEPS:-2000}"
rounds="${ROUNDS:-3}"
for algo in pqm dqn; do
    for threads in 1 2; do
        best_rust=0
        best_torch=0
        # Interleave the two implementations and keep each one's best round:
        # the machine is shared and noisy.
        for _ in $(seq "$rounds"); do
            r=$(./target/release/pqm bench train-step --env bitflip --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)
            t=$(.venv-bench/bin/python benches/torch_bitflip.py --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)
            best_rust=$(python3 -c "print(max($best_rust, $r))")
            best_torch=$(python3 -c "print(max($best_torch, $t))")
        done
        ratio=$(python3 -c "print(f'{$best_rust / $best_torch:.2f}')")
        echo "train-step bitflip algo=$algo threads=$threads candle_steps_per_s=$best_rust pytorch_steps_per_s=$best_torch ratio=$ratio"
    done
done
