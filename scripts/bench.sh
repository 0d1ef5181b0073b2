#!/usr/bin/env bash
# Benchmarks, each against its anchor in the same run (ratios are what to
# quote: the machine is shared and noisy). Usage: scripts/bench.sh [all|train-step|sim]
#  - train-step: candle (pqm) vs PyTorch CPU on the bit-flip update; installs
#    PyTorch into .venv-bench on first use (several GB; the test command never does);
#  - train-step-fetch: the same on FetchPush, continuous PQM (paper sizes) and
#    DDPG+HER (3 x 256), against benches/torch_fetch.py;
#  - sim: the Rust Fetch env vs gymnasium-robotics' env.step, the physics-only
#    limit, and 1/2/4 environments side by side;
#  - epoch-fetch (not in `all`: minutes a round): one training epoch of the
#    recipes of checkpoints/fetch-push-pqm, fetch-push-ddpg and
#    fetch-multitask-pqm, sequential against --collect-ahead (the episodes
#    collected on the second core) and, for PQM, --parallel-updates (the
#    critic's update on the second core) and both, interleaved; epoch wall
#    time and env / optimisation steps per second from each run's curve.csv;
#  - time-to-09 (not in `all`: an hour or more): Stable-Baselines3's
#    DDPG+HER on gymnasium-robotics' FetchPush-v4 (benches/sb3_fetch_push.py,
#    installed into .venv-sb3 on first use, several GB) for EPOCHS (60)
#    epochs of 20 000 env steps, one core; its curve.csv goes to
#    runs/sb3-push-ddpg-her-s$SEED for `pqm compare --reach 0.9`.
set -euo pipefail
cd "$(dirname "$0")/.."
which="${1:-all}"
./scripts/setup.sh
rounds="${ROUNDS:-3}"
best() { python3 -c "import sys; print(max(float(x) for x in sys.argv[1:]))" "$@"; }
fastest() { python3 -c "import sys; print(min(float(x) for x in sys.argv[1:]))" "$@"; }
ratio() { python3 -c "import sys; print(f'{float(sys.argv[1]) / float(sys.argv[2]):.2f}')" "$1" "$2"; }

torch_venv() {
    if ! .venv-bench/bin/python -c 'import torch, numpy' 2>/dev/null; then
        python3 -m venv .venv-bench
        .venv-bench/bin/pip install -q torch numpy
    fi
}

if [ "$which" = all ] || [ "$which" = train-step ]; then
    torch_venv
    steps="${STEPS:-2000}"
    for algo in pqm dqn; do
        for threads in 1 2; do
            r=(); t=()
            # Interleave the implementations; keep each one's best round.
            for _ in $(seq "$rounds"); do
                r+=("$(./target/release/pqm bench train-step --env bitflip --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)")
                t+=("$(.venv-bench/bin/python benches/torch_bitflip.py --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)")
            done
            br=$(best "${r[@]}"); bt=$(best "${t[@]}")
            echo "train-step bitflip algo=$algo threads=$threads candle_steps_per_s=$br pytorch_steps_per_s=$bt ratio=$(ratio "$br" "$bt")"
        done
    done
fi

if [ "$which" = all ] || [ "$which" = train-step-fetch ]; then
    torch_venv
    steps="${FETCH_STEPS:-200}"
    for algo in pqm ddpg; do
        for threads in 1 2; do
            r=(); t=()
            for _ in $(seq "$rounds"); do
                r+=("$(./target/release/pqm bench train-step --env fetch-push --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)")
                t+=("$(.venv-bench/bin/python benches/torch_fetch.py --algo "$algo" --threads "$threads" --steps "$steps" | tail -1 | cut -d= -f2)")
            done
            br=$(best "${r[@]}"); bt=$(best "${t[@]}")
            echo "train-step fetch-push algo=$algo threads=$threads candle_steps_per_s=$br pytorch_steps_per_s=$bt ratio=$(ratio "$br" "$bt")"
        done
    done
fi

if [ "$which" = all ] || [ "$which" = sim ]; then
    steps="${SIM_STEPS:-5000}"
    for env in fetch-reach fetch-push fetch-pick-and-place; do
        r=(); p=()
        for _ in $(seq "$rounds"); do
            out=$(./target/release/pqm bench sim --env "$env" --steps "$steps" --envs 1,2,4)
            echo "$out" | grep -v '^steps_per_s=' | sed 's/^/  /'
            r+=("$(echo "$out" | tail -1 | cut -d= -f2)")
            p+=("$(.deps/venv/bin/python benches/fetch_sim_python.py --env "$env" --steps "$steps" 2>/dev/null | tail -1 | cut -d= -f2)")
        done
        br=$(best "${r[@]}"); bp=$(best "${p[@]}")
        echo "sim env=$env rust_steps_per_s=$br python_gym_steps_per_s=$bp ratio=$(ratio "$br" "$bp")"
    done
fi

if [ "$which" = epoch-fetch ]; then
    runs=$(mktemp -d)
    trap 'rm -rf "$runs"' EXIT
    # wall_s, env steps/s, optimisation steps/s of a run's one epoch.
    epoch_figures() {
        python3 - "$1/curve.csv" <<'PY'
import csv, sys
row = list(csv.DictReader(open(sys.argv[1])))[-1]
wall = float(row["wall_s"])
print(f"{wall:.1f} {int(row['env_steps']) / wall:.1f} {int(row['opt_steps']) / wall:.2f}")
PY
    }
    # The schedules of a recipe: sequential, collecting ahead and, for PQM,
    # the critic's update beside the actor's and aimer's, alone and with
    # collecting ahead.
    schedule_flags() {
        case "$1" in
            sequential) ;;
            ahead) echo --collect-ahead ;;
            parallel) echo --parallel-updates ;;
            both) echo --collect-ahead --parallel-updates ;;
        esac
    }
    for recipe in fetch-push-pqm fetch-push-ddpg fetch-multitask-pqm; do
        modes=(sequential ahead)
        [ "$recipe" != fetch-push-ddpg ] && modes+=(parallel both)
        declare -A walls=()
        for round in $(seq "$rounds"); do
            for mode in "${modes[@]}"; do
                read -r -a flag <<<"$(schedule_flags "$mode")"
                out="$runs/$recipe-$mode-$round"
                ./target/release/pqm train --config "checkpoints/$recipe/model/config.yaml" \
                    --epochs 1 --seed 1 "${flag[@]}" --out "$out" >/dev/null 2>&1
                read -r wall env_rate opt_rate <<<"$(epoch_figures "$out")"
                echo "  epoch-fetch recipe=$recipe mode=$mode round=$round wall_s=$wall env_steps_per_s=$env_rate opt_steps_per_s=$opt_rate"
                walls[$mode]="${walls[$mode]:-} $wall"
            done
        done
        # Each schedule's best round against the sequential one's.
        bs=$(fastest ${walls[sequential]})
        for mode in "${modes[@]}"; do
            bm=$(fastest ${walls[$mode]})
            echo "epoch-fetch recipe=$recipe mode=$mode wall_s=$bm speedup=$(ratio "$bs" "$bm")"
        done
        unset walls
    done
fi

if [ "$which" = time-to-09 ]; then
    if ! .venv-sb3/bin/python -c 'import torch, stable_baselines3, gymnasium_robotics' 2>/dev/null; then
        python3 -m venv .venv-sb3
        .venv-sb3/bin/pip install -q torch stable-baselines3 gymnasium==1.4.0 gymnasium-robotics==1.4.2 mujoco==3.17.0
    fi
    seed="${SEED:-1}"
    .venv-sb3/bin/python benches/sb3_fetch_push.py --seed "$seed" --epochs "${EPOCHS:-60}" \
        --out "runs/sb3-push-ddpg-her-s$seed"
fi
