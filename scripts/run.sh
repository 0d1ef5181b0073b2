#!/usr/bin/env bash
# The README's main command: the node suite on one machine (fetch_sim in
# real time, pqm_node, the push aimer) serving the repository's trained
# FetchPush checkpoint; sends one goal on /pqm/goal, prints the arm's
# progress to it, saves what fetch_sim's camera saw as
# runs/demo-<time>/episode.gif, then stops every node.
#
# Usage: scripts/run.sh [X Y Z]   (the goal for the puck, metres; default 1.25 0.80 0.42)
# Environment: ROS_DOMAIN_ID (default: a free-looking one in 100..199),
#              PQM_WEIGHTS (a run folder to serve instead of checkpoints/fetch-push-pqm).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -ne 0 ] && [ $# -ne 3 ]; then
  echo "usage: scripts/run.sh [X Y Z]" >&2; exit 2
fi
if [ $# -eq 3 ]; then goal=("$@"); else goal=(1.25 0.80 0.42); fi
./scripts/setup.sh
domain="${ROS_DOMAIN_ID:-$((100 + RANDOM % 100))}"
run="runs/demo-$(date +%Y%m%d-%H%M%S)"
weights=(); [ -n "${PQM_WEIGHTS:-}" ] && weights=(--weights "$PQM_WEIGHTS")
mkdir -p "$run"
launch_scripts/suite.sh --serve --task fetch-push --domain-id "$domain" --run "$run" "${weights[@]}" >"$run/suite.out" 2>&1 &
suite=$!
trap 'kill -TERM "$suite" 2>/dev/null || true; wait "$suite" 2>/dev/null || true' EXIT
# The suite is up when it says so (or has died).
for _ in $(seq 100); do
  grep -q "suite running" "$run/suite.out" 2>/dev/null && break
  kill -0 "$suite" 2>/dev/null || { echo "run.sh: the suite did not start (logs in $run):" >&2; cat "$run/suite.out" >&2; exit 1; }
  sleep 0.2
done
echo "goal for push: ${goal[*]} (domain $domain, logs in $run)"
# The camera's frames of the episode, kept until the goal is followed.
./target/release/pqm echo camera/image_raw --domain-id "$domain" --gif "$run/episode.gif" --timeout 60 >/dev/null 2>"$run/camera.err" &
camera=$!
set +e
./target/release/pqm goal push "${goal[@]}" --domain-id "$domain" --follow --every 5 --timeout 30
status=$?
sleep 2  # the camera keeps the arm holding the goal a moment longer
kill -INT "$camera" 2>/dev/null
wait "$camera"
set -e
if [ -s "$run/episode.gif" ]; then
  echo "run.sh: the camera's view of the episode: $run/episode.gif"
else
  echo "run.sh: no camera frames were saved ($(tail -n 1 "$run/camera.err" 2>/dev/null))"
fi
case $status in
  0) echo "run.sh: the arm pushed the puck to the goal" ;;
  *) echo "run.sh: the suite served the goal, but the puck did not reach it (see above; docs/RESULTS.md has the checkpoint's success rate)" ;;
esac
