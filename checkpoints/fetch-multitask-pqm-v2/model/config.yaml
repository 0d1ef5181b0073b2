# pqm continuous-control run: weights.safetensors (networks, normalisers), resume.safetensors (what --resume continues from)
format: 2
written_by:
  program: train
  epoch: 4
  env_steps: 120000
  opt_steps: 8000
  dropped_episodes: 0
family: fetch
config:
  env: fetch-pick-and-place
  algo: pqm
  seed: 2
  epochs: 10
  cycles_per_epoch: 50
  episodes_per_cycle: 4
  opt_steps_per_cycle: 40
  test_episodes: 10
  random_eps: 0.3
  noise_eps: 0.2
  buffer_size: 1000000
  replay_k: 4.0
  goal_tolerance: 0.05
  moved_share: 0.5
  moved_min_motion: 0.05
  grasped_start_share: 0.5
  grasped_start_max_lift: 0.45
  pqm:
    hidden:
    - 256
    - 256
    - 256
    aimer_hidden:
    - 256
    - 256
    - 256
    lambda1: 500.0
    lambda2: 50.0
    validity_sigmas: 5.0
    action_l2: 1.0
    aimer_target_weight: 1.0
    max_steps: null
    other_targets: random
    aimer_anchor_weight: 5.0
    actor_aimer_weight: 1.0
    new_task_critic_lr: 0.0
    polyak: 0.95
    batch_size: 256
    adam:
      lr: 0.0001
      beta1: 0.9
      beta2: 0.999
      eps: 1e-8
  ddpg:
    hidden:
    - 256
    - 256
    - 256
    action_l2: 1.0
    polyak: 0.95
    batch_size: 256
    adam:
      lr: 0.0001
      beta1: 0.9
      beta2: 0.999
      eps: 1e-8
  tasks:
  - name: reach
    coordinates:
    - gripper_x
    - gripper_y
    - gripper_z
    region:
      half_width: 0.15
      offset:
      - 0.0
      - 0.0
      - 0.0
      height: free
      lifted_share: 0.0
      max_lift: 0.45
    tolerance: 0.05
  - name: push
    coordinates:
    - object_x
    - object_y
    - object_z
    region:
      half_width: 0.15
      offset:
      - 0.0
      - 0.0
      - 0.0
      height: table
      lifted_share: 0.0
      max_lift: 0.45
    tolerance: 0.05
  - name: pick_and_place
    coordinates:
    - object_x
    - object_y
    - object_z
    region:
      half_width: 0.15
      offset:
      - 0.0
      - 0.0
      - 0.0
      height: table
      lifted_share: 0.5
      max_lift: 0.45
    tolerance: 0.05
  transferred_from: checkpoints/fetch-multitask-pqm-lifts
  transferred_aimers:
  - reach=reach
  - push=push
  - pick_and_place=pick_and_place
  task_turns:
  - from_epoch: 1
    turns:
    - 1
    - 2
    - 2
