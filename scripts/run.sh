#!/usr/bin/env bash
# The README's main command: the node suite on one machine (fetch_sim in
# real time, pqm_node, the task's aimer) serving the repository's trained
# checkpoint; sends one goal of TASK on /pqm/goal, prints the arm's
# progress to it, saves what fetch_sim's camera saw as
# runs/demo-<time>/episode.gif and records every topic of the episode as a
# rosbag2 bag in runs/demo-<time>/bag/ (MCAP), then stops every node.
#
# With checkpoints/fetch-multitask-pqm-v2 present, the suite is one arm
# serving reach, push and pick_and_place on one metric (suite.sh --tasks);
# otherwise the task's own single-task checkpoint.
#
# Usage: scripts/run.sh [TASK] [X Y Z]
#   TASK: push (default), reach or pick_and_place
#   X Y Z: the goal (metres; default per task: push 1.25 0.80 0.42 for the
#          puck, reach 1.30 0.75 0.60 for the gripper, pick_and_place
#          1.25 0.80 0.60 for the block)
# Environment: ROS_DOMAIN_ID (default: a free-looking one in 100..199),
#              PQM_WEIGHTS (a run folder to serve instead).
set -euo pipefail
cd "$(dirname "$0")/.."
task=push
case "${1:-}" in reach|push|pick_and_place) task="$1"; shift ;; esac
if [ $# -ne 0 ] && [ $# -ne 3 ]; then
  echo "usage: scripts/run.sh [reach|push|pick_and_place] [X Y Z]" >&2; exit 2
fi
case "$task" in
  push) default_goal=(1.25 0.80 0.42) single=checkpoints/fetch-push-pqm ;;
  reach) default_goal=(1.30 0.75 0.60) single=checkpoints/fetch-reach-pqm ;;
  pick_and_place) default_goal=(1.25 0.80 0.60) single=checkpoints/fetch-pick-and-place-pqm-epoch96 ;;
esac
if [ $# -eq 3 ]; then goal=("$@"); else goal=("${default_goal[@]}"); fi
./scripts/setup.sh
domain="${ROS_DOMAIN_ID:-$((100 + RANDOM % 100))}"
run="runs/demo-$(date +%Y%m%d-%H%M%S)"
one_arm=checkpoints/fetch-multitask-pqm-v2
if [ -f "$one_arm/model/weights.safetensors" ]; then
  suite_args=(--tasks reach,push,pick_and_place --weights "${PQM_WEIGHTS:-$one_arm}")
else
  suite_args=(--task "fetch-${task//_/-}" --weights "${PQM_WEIGHTS:-$single}")
fi
mkdir -p "$run"
launch_scripts/suite.sh --serve "${suite_args[@]}" --domain-id "$domain" --run "$run" >"$run/suite.out" 2>&1 &
suite=$!
trap 'kill -TERM "$suite" 2>/dev/null || true; wait "$suite" 2>/dev/null || true' EXIT
# The suite is up when it says so (or has died).
for _ in $(seq 100); do
  grep -q "suite running" "$run/suite.out" 2>/dev/null && break
  kill -0 "$suite" 2>/dev/null || { echo "run.sh: the suite did not start (logs in $run):" >&2; cat "$run/suite.out" >&2; exit 1; }
  sleep 0.2
done
echo "goal for $task: ${goal[*]} (domain $domain, logs in $run)"
# The episode as a rosbag2 bag: every topic of the suite (pqm record).
./target/release/pqm record -o "$run/bag" --domain-id "$domain" >"$run/record.out" 2>&1 &
recorder=$!
# The camera's frames of the episode, kept until the goal is followed.
./target/release/pqm echo camera/image_raw --domain-id "$domain" --gif "$run/episode.gif" --timeout 60 >/dev/null 2>"$run/camera.err" &
camera=$!
sleep 2  # the recorder's readers match the suite's writers
set +e
./target/release/pqm goal "$task" "${goal[@]}" --domain-id "$domain" --follow --every 5 --timeout 30
status=$?
sleep 2  # the camera keeps the arm holding the goal a moment longer
kill -INT "$camera" "$recorder" 2>/dev/null
wait "$camera"
wait "$recorder"
set -e
if [ -f "$run/bag/metadata.yaml" ]; then
  echo "run.sh: the episode recorded as a rosbag2 bag: $run/bag ($(tail -n 1 "$run/record.out" | sed 's/^recorded //'))"
  echo "        pqm bag info $run/bag; ros2 bag info $run/bag; Foxglove opens $run/bag/bag_0.mcap"
else
  echo "run.sh: the bag was not closed ($(tail -n 1 "$run/record.out" 2>/dev/null))"
fi
if [ -s "$run/episode.gif" ]; then
  echo "run.sh: the camera's view of the episode: $run/episode.gif"
else
  echo "run.sh: no camera frames were saved ($(tail -n 1 "$run/camera.err" 2>/dev/null))"
fi
case $status in
  0) echo "run.sh: the arm reached the $task goal" ;;
  *) echo "run.sh: the suite served the $task goal, but it was not reached (see above; docs/RESULTS.md has the checkpoint's success rate)" ;;
esac
