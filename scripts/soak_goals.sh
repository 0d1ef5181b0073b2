#!/usr/bin/env bash
# Every goal answered, soaked: the served one arm (reach, push,
# pick_and_place of the multi-task checkpoint) with a learning arm training
# `lift` online until its hold fires, and two Eclipse Cyclone DDS clients
# (tests/python/goal_soak.py) sending goals of mixed tasks, alternately on
# /pqm/goal and through the goal action, each one every PERIOD seconds.
# Each client checks that every goal got its task's target and every
# action goal its result (or its refusal, for the malformed tenth ones).
# Prints each client's JSON line (sent, lost, goal-to-first-target p50 /
# p99 / max per path, result statuses) and whether the hold fired; the
# figures go into docs/RELIABILITY.md.
#
# Usage: scripts/soak_goals.sh [--goals N] [--period S] [--domain-id D]
#   defaults: 300 goals (150 per client), one per client every 4 s (10
#   minutes), domain 130. Needs ./scripts/setup.sh (the release binaries,
#   the tests' venv with cyclonedds: PQM_PROFILE=dev ./scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
goals=300 period=4.0 domain=130
while [ $# -gt 0 ]; do
  case "$1" in
    --goals) goals="$2"; shift 2 ;;
    --period) period="$2"; shift 2 ;;
    --domain-id) domain="$2"; shift 2 ;;
    -h|--help) sed -n 2,17p "$0"; exit 0 ;;
    *) echo "soak_goals.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
python=.deps/venv/bin/python
[ -x "$python" ] || { echo "soak_goals.sh: $python is missing: run PQM_PROFILE=dev ./scripts/setup.sh" >&2; exit 2; }
run="runs/soak-goals-$(date +%Y%m%d-%H%M%S)"
# The clients are Cyclone DDS in rmw_cyclonedds' service layout.
export RMW_IMPLEMENTATION=rmw_cyclonedds_cpp
mkdir -p "$run"
launch_scripts/suite.sh --serve --tasks reach,push,pick_and_place --learn-task lift \
  --camera-hz 0 --domain-id "$domain" --run "$run/suite" >"$run/suite.out" 2>&1 &
suite=$!
trap 'kill -TERM "$suite" 2>/dev/null || true; wait "$suite" 2>/dev/null || true' EXIT
sleep 8
per=$((goals / 2))
echo "soak_goals: 2 clients x $per goals, one each every $period s, domain $domain, logs in $run"
"$python" tests/python/goal_soak.py "$domain" --goals "$per" --period "$period" --seed 1 >"$run/client1.json" &
c1=$!
"$python" tests/python/goal_soak.py "$domain" --goals "$per" --period "$period" --seed 2 >"$run/client2.json" &
c2=$!
status=0
wait "$c1" || status=1
wait "$c2" || status=1
cat "$run/client1.json" "$run/client2.json"
if grep -q "training stops, these weights are held" "$run/suite/trainer.log"; then
  echo "hold: $(grep 'training stops, these weights are held' "$run/suite/trainer.log" | head -1 | sed 's/.*INFO //')"
else
  echo "hold: did not fire"
fi
exit "$status"
