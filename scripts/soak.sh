#!/usr/bin/env bash
# Load: N simulators in lockstep (each with its own pqm_node and aimer_node
# in namespace /simK, transitions and weights on the shared topics) feeding
# one trainer_node, for a bounded time, on loopback. Prints transitions
# published vs received, trainer updates per second, the trainer's RSS over
# time and each simulator's state-to-action latency; the figures go into
# docs/RELIABILITY.md.
#
# Usage: scripts/soak.sh [--sims N] [--minutes M] [--hidden H] [--domain-id D]
#   defaults: 4 simulators, 10 minutes, networks 64,64 (small: 13 processes
#   share the cores), domain 120.
set -euo pipefail
cd "$(dirname "$0")/.."
sims=4 minutes=10 hidden=64,64 domain=120
while [ $# -gt 0 ]; do
  case "$1" in
    --sims) sims="$2"; shift 2 ;;
    --minutes) minutes="$2"; shift 2 ;;
    --hidden) hidden="$2"; shift 2 ;;
    --domain-id) domain="$2"; shift 2 ;;
    -h|--help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "soak.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
bin="${PQM_BIN_DIR:-target/release}"
for b in fetch_sim pqm_node aimer_node trainer_node; do
  [ -x "$bin/$b" ] || { echo "soak.sh: $bin/$b is missing: run ./scripts/setup.sh" >&2; exit 2; }
done
run="runs/soak-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$run"
export ROS_DOMAIN_ID="$domain"
nets=(-p "hidden:=[$hidden]" -p "aimer_hidden:=[$hidden]" -p env:=fetch-reach)
shared=(-r pqm/transitions:=/pqm/transitions -r pqm/weights:=/pqm/weights)
pids=()
stop_all() {
  for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap stop_all EXIT
"$bin/trainer_node" --ros-args "${nets[@]}" -p "checkpoint_dir:=$run/trainer" -p checkpoint_period_s:=60.0 -p buffer_size:=100000 >"$run/trainer.log" 2>&1 &
trainer=$!; pids+=("$trainer")
for k in $(seq 0 $((sims - 1))); do
  ns=(-r "__ns:=/sim$k" "${shared[@]}")
  "$bin/pqm_node" --ros-args "${ns[@]}" "${nets[@]}" >"$run/pqm$k.log" 2>&1 & pids+=($!)
  "$bin/aimer_node" --ros-args "${ns[@]}" "${nets[@]}" -p task:=reach >"$run/aimer$k.log" 2>&1 & pids+=($!)
done
sleep 2
sim_pids=()
for k in $(seq 0 $((sims - 1))); do
  "$bin/fetch_sim" --ros-args -r "__ns:=/sim$k" "${shared[@]}" -p env:=fetch-reach -p clock_mode:=lockstep \
    -p test_every:=0 -p "sim_id:=sim$k" -p "seed:=$((k + 1))" >"$run/sim$k.log" 2>&1 &
  sim_pids+=($!); pids+=($!)
done
echo "soak: $sims simulators -> 1 trainer for $minutes min, logs in $run"
echo "t_s,trainer_rss_kb" >"$run/rss.csv"
end=$(( $(date +%s) + minutes * 60 )); start=$(date +%s)
while [ "$(date +%s)" -lt "$end" ]; do
  kill -0 "$trainer" 2>/dev/null || { echo "soak: the trainer died" >&2; tail -20 "$run/trainer.log" >&2; exit 1; }
  echo "$(( $(date +%s) - start )),$(awk '/VmRSS/ {print $2}' "/proc/$trainer/status")" >>"$run/rss.csv"
  sleep 10
done
# Stop the simulators first, let the last transitions arrive, then the trainer.
for p in "${sim_pids[@]}"; do kill -INT "$p"; done
for p in "${sim_pids[@]}"; do wait "$p" 2>/dev/null || true; done
sleep 3
stop_all
trap - EXIT
published=0
for k in $(seq 0 $((sims - 1))); do
  n=$(grep -o 'transitions_published=[0-9]*' "$run/sim$k.log" | tail -1 | cut -d= -f2)
  published=$((published + ${n:-0}))
  echo "sim$k: $(grep 'state-to-action summary' "$run/sim$k.log" | tail -1 | grep -o 'steps=.*latency_max_us="[0-9]*"')"
done
line=$(grep 'stopping' "$run/trainer.log" | tail -1)
received=$(echo "$line" | grep -o 'received=[0-9]*' | cut -d= -f2)
opt=$(echo "$line" | grep -o 'opt_steps=[0-9]*' | cut -d= -f2)
echo "trainer: $line" | sed 's/.*INFO //'
echo "published=$published received=$received ratio=$(python3 -c "print(f'{$received / max($published, 1):.4f}')")"
echo "trainer_updates_per_s=$(python3 -c "print(f'{$opt / ($minutes * 60):.1f}')")"
echo "trainer RSS (kB) every 10 s: $(tail -n +2 "$run/rss.csv" | cut -d, -f2 | tr '\n' ' ')"
