# Serving the repository's trained FetchPush checkpoint in real time
# (launch_scripts/suite.sh --serve --task fetch-push).
/**:
  ros__parameters:
    env: fetch-push
    weights: checkpoints/fetch-push-pqm
fetch_sim:
  ros__parameters:
    mode: serve
    clock_mode: realtime
    rate_hz: 25.0
pqm_node:
  ros__parameters:
    max_target_lag_steps: 5
    target_wait_s: 0.02
    # Keep the puck at the goal once it is there (ours, not the paper's).
    hold_at_goal: true
aimer_push:
  ros__parameters:
    task: push
